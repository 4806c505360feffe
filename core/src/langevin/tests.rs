use super::*;

fn settings(every: u32) -> SamplerSettings {
    SamplerSettings {
        level_every: every,
        steps_per_level: 5,
        eps: 1e-5,
        denoise: true,
    }
}

#[test]
fn evaluations_match_the_paper_and_the_host() {
    // 260 levels x 5 + 1 = 1,301 (the paper's schedule).
    assert_eq!(settings(1).evaluations(260), 1301);
    // Host `Levels::Every(8)` on 260 levels: 0, 8, ..., 256 and 259 = 34 levels.
    assert_eq!(settings(8).visited_levels(260), 34);
    // A stride that lands on the last level adds nothing: 0, 3, 6, 9 of 10.
    assert_eq!(settings(3).visited_levels(10), 4);
    assert_eq!(settings(0).visited_levels(10), 0);
    assert_eq!(settings(1000).visited_levels(260), 2);
}

/// A random ngf 4, 8-node network, a 6-level schedule and its sampler buffers.
fn with_small_net(f: impl FnOnce(&Ncsnv2<'_>, &Schedule, &mut [f32])) {
    let w = crate::nn::ncsnv2::tests::random_weights(4, 11);
    let net = crate::nn::ncsnv2::tests::net(4, 8, &w);
    let schedule = Schedule {
        sigma_max: 2.0,
        sigma_min: 0.05,
        levels: 6,
        steps_per_level: 2,
        eps: 1e-3,
        denoise: true,
    };
    let mut scratch = std::vec![0f32; guided_scratch_len(4, 8)];
    f(&net, &schedule, &mut scratch);
}

#[test]
fn inpainting_with_nothing_known_is_plain_sampling() {
    with_small_net(|net, schedule, scratch| {
        let settings = SamplerSettings::from_schedule(schedule);
        let (mut plain, mut painted) = ([0f32; 48], [0f32; 48]);
        sample(
            net,
            schedule,
            &settings,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut plain,
        )
        .unwrap();
        let known = Known {
            values: &[0.25; 48],
            known: &[false; 48],
            guidance: 0.0,
            shift: None,
        };
        sample_inpainted(
            net,
            schedule,
            &settings,
            known,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut painted,
        )
        .unwrap();
        assert_eq!(plain.map(f32::to_bits), painted.map(f32::to_bits));
    });
}

/// Three samples drawn together equal each drawn alone from its stream, bit for bit:
/// plain, and inpainted with guidance. The batch shares the network calls only.
#[test]
fn a_batch_of_samples_equals_the_samples_drawn_one_by_one() {
    with_small_net(|net, schedule, scratch| {
        let settings = SamplerSettings::from_schedule(schedule);
        let mut values = [0f32; 48];
        let mut mask = [false; 48];
        for i in [0, 7, 8, 15] {
            values[i] = 0.25;
            mask[i] = true;
        }
        for known in [
            None,
            Some(Known {
                values: &values,
                known: &mask,
                guidance: 4.0,
                shift: None,
            }),
        ] {
            let mut alone = [0f32; 3 * 48];
            for (b, image) in alone.chunks_mut(48).enumerate() {
                let mut stream = NoiseStream::new(5, b as u64);
                match known {
                    Some(k) => sample_inpainted(net, schedule, &settings, k, &mut stream, scratch, image).unwrap(),
                    None => sample(net, schedule, &settings, &mut stream, scratch, image).unwrap(),
                };
            }
            let mut streams: std::vec::Vec<NoiseStream> = (0..3).map(|b| NoiseStream::new(5, b)).collect();
            let mut buffers = std::vec![0f32; batch_buffers_len(8, 3, known.is_some())];
            let mut together = [0f32; 3 * 48];
            let mut net_scratch = std::vec![0f32; Ncsnv2::scratch_len(4, 8)];
            let mut score = NetScore {
                net,
                scratch: &mut net_scratch,
            };
            let stats = sample_batch(
                &mut score,
                schedule,
                &settings,
                known,
                &mut streams,
                &mut buffers,
                &mut together,
            )
            .unwrap();
            assert_eq!(stats.evaluations, if known.is_some() { 25 } else { 13 });
            assert!(
                alone.iter().zip(&together).all(|(a, b)| a.to_bits() == b.to_bits()),
                "guided {}",
                known.is_some()
            );
            assert_ne!(together[..48], together[48..96]);
            // Too few buffers and a stream count that does not match the images are errors.
            let short = sample_batch(
                &mut score,
                schedule,
                &settings,
                known,
                &mut streams,
                &mut buffers[..10],
                &mut together,
            );
            assert!(matches!(short, Err(SampleError::Length { .. })));
            let wrong = sample_batch(
                &mut score,
                schedule,
                &settings,
                known,
                &mut streams[..2],
                &mut buffers,
                &mut together,
            );
            assert!(matches!(wrong, Err(SampleError::Length { .. })));
        }
    });
}

#[test]
fn inpainting_returns_the_known_values_and_changes_the_rest() {
    with_small_net(|net, schedule, scratch| {
        let settings = SamplerSettings::from_schedule(schedule);
        let mut values = [0f32; 48];
        let mut mask = [false; 48];
        for (i, (v, m)) in values.iter_mut().zip(mask.iter_mut()).enumerate() {
            // The time row and one position, with values outside the clamp range too.
            if i <= 8 {
                *v = 0.1 * i as f32 - 0.2;
                *m = true;
            }
        }
        let (mut plain, mut painted) = ([0f32; 48], [0f32; 48]);
        sample(
            net,
            schedule,
            &settings,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut plain,
        )
        .unwrap();
        let known = Known {
            values: &values,
            known: &mask,
            guidance: 0.0,
            shift: None,
        };
        let stats = sample_inpainted(
            net,
            schedule,
            &settings,
            known,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut painted,
        )
        .unwrap();
        assert_eq!(stats.evaluations, 13);
        let mut guided = [0f32; 48];
        let with_guidance = Known { guidance: 4.0, ..known };
        let stats = sample_inpainted(
            net,
            schedule,
            &settings,
            with_guidance,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut guided,
        )
        .unwrap();
        assert_eq!(stats.evaluations, 25);
        assert_eq!(with_guidance.evaluations(&settings, schedule.levels), 25);
        for image in [&painted, &guided] {
            for i in 0..48 {
                if mask[i] {
                    assert_eq!(image[i], values[i], "entry {i}");
                } else {
                    assert!((0.0..=1.0).contains(&image[i]));
                }
            }
        }
        // The unknown entries saw other inputs (and, guided, other scores), so they differ.
        assert!((9..48).any(|i| painted[i] != plain[i]));
        assert!((9..48).any(|i| guided[i] != painted[i]));
    });
}

#[test]
fn known_buffers_of_the_wrong_length_are_refused() {
    with_small_net(|net, schedule, scratch| {
        let settings = SamplerSettings::from_schedule(schedule);
        let mut image = [0f32; 48];
        let known = Known {
            values: &[0.0; 47],
            known: &[false; 48],
            guidance: 0.0,
            shift: None,
        };
        let r = sample_inpainted(
            net,
            schedule,
            &settings,
            known,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut image,
        );
        assert_eq!(
            r,
            Err(SampleError::Length {
                what: "known values",
                expected: 48,
                got: 47
            })
        );
        // Guidance needs two more images of scratch than plain sampling.
        let guided = Known {
            values: &[0.0; 48],
            known: &[true; 48],
            guidance: 1.0,
            shift: None,
        };
        let plain_len = scratch_len(4, 8);
        let r = sample_inpainted(
            net,
            schedule,
            &settings,
            guided,
            &mut NoiseStream::new(3, 1),
            &mut scratch[..plain_len],
            &mut image,
        );
        let (needed, got) = (guided_scratch_len(4, 8), scratch_len(4, 8));
        assert_eq!(
            r,
            Err(SampleError::Length {
                what: "sampler scratch",
                expected: needed,
                got
            })
        );
        let nan = Known {
            guidance: f32::NAN,
            ..guided
        };
        let r = sample_inpainted(
            net,
            schedule,
            &settings,
            nan,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut image,
        );
        assert!(matches!(r, Err(SampleError::Settings(_))));
        // The end shift belongs to the few-step sampler.
        let shifted = Known {
            shift: Some(EndShift { rate: [1.0, 1.0] }),
            ..guided
        };
        let r = sample_inpainted(
            net,
            schedule,
            &settings,
            shifted,
            &mut NoiseStream::new(3, 1),
            scratch,
            &mut image,
        );
        assert_eq!(
            r,
            Err(SampleError::Settings("the end shift is for the few-step sampler only"))
        );
    });
}

#[test]
fn subsampled_settings_scale_eps_by_the_work_removed() {
    let schedule = Schedule {
        sigma_max: 10.0,
        sigma_min: 0.01,
        levels: 260,
        steps_per_level: 5,
        eps: 1e-5,
        denoise: true,
    };
    let onboard = SamplerSettings::onboard(&schedule);
    assert_eq!(onboard.evaluations(260), 28);
    assert_eq!(
        (onboard.level_every, onboard.steps_per_level, onboard.denoise),
        (10, 1, true)
    );
    assert!((onboard.eps - 5e-4).abs() < 1e-18);
    assert_eq!(
        SamplerSettings::subsampled(&schedule, 1, 5),
        SamplerSettings::from_schedule(&schedule)
    );
    // Every 4th level at T = 5: four times the step.
    assert!((SamplerSettings::subsampled(&schedule, 4, 5).eps - 4e-5).abs() < 1e-18);
}

#[test]
fn ode_evaluation_counts() {
    // Every level: 259 Euler steps + denoising; Heun doubles the steps.
    assert_eq!(ode_evaluations(260, 1, OdeMethod::Euler), 260);
    assert_eq!(ode_evaluations(260, 1, OdeMethod::Heun), 518);
    // Levels 0, 26, ..., 234, 259: 11 visited, 10 steps.
    assert_eq!(ode_evaluations(260, 26, OdeMethod::Euler), 11);
}

#[test]
fn unscale_inverts_the_scaling() {
    use crate::weights::Range;
    let scaling = Scaling {
        t_max_s: 100.0,
        ranges: [
            Range { min: 0.0, max: 100.0 },
            Range { min: -2.0, max: 2.0 },
            Range { min: -4.0, max: 4.0 },
            Range { min: 1.0, max: 3.0 },
            Range { min: 0.0, max: 1.0 },
        ],
    };
    let image = [0.5f32, 1.0, 0.25, 0.75, 0.0, 1.0, 0.5, 0.5, 0.25, 0.75, 0.0, 0.0];
    let mut traj = [0.0; 10];
    unscale(&scaling, &image, &mut traj).unwrap();
    assert_eq!(traj, [50.0, 100.0, -1.0, 1.0, -4.0, 4.0, 2.0, 2.0, 0.25, 0.75]);
    assert!(matches!(
        unscale(&scaling, &image[..11], &mut traj),
        Err(SampleError::Length { .. })
    ));
    assert!(matches!(
        unscale(&scaling, &image, &mut traj[..9]),
        Err(SampleError::Length { .. })
    ));
    // Value by value: the time row by t_max_s, rows 1-4 by their ranges, the padding row and
    // rows past it zero.
    for (row, v, image_v) in [(0, 50.0, 0.5f32), (1, -1.0, 0.25), (3, 2.5, 0.75), (4, 0.0, 0.0)] {
        assert_eq!(scaling.scale(row, v), image_v, "row {row}");
        assert_eq!(scaling.unscale(row, f64::from(image_v)), v, "row {row}");
    }
    assert_eq!((scaling.scale(5, 3.0), scaling.unscale(5, 3.0)), (0.0, 0.0));
    assert_eq!((scaling.scale(9, 3.0), scaling.unscale(usize::MAX, 3.0)), (0.0, 0.0));
}
