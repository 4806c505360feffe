use super::*;
use std::vec;
use std::vec::Vec;

/// A random ngf 4, 8-node network and scratch for the guided sampler.
fn with_small_net(f: impl FnOnce(&Ncsnv2<'_>, &mut [f32])) {
    let w = crate::nn::ncsnv2::tests::random_weights(4, 11);
    let net = crate::nn::ncsnv2::tests::net(4, 8, &w);
    let mut scratch = vec![0f32; scratch_len(4, 8, true)];
    f(&net, &mut scratch);
}

fn small(step: Step, level: NoiseLevel) -> EdmSettings {
    EdmSettings {
        steps: 4,
        sigma_max: 2.0,
        sigma_min: 0.01,
        rho: 5.0,
        level,
        high: Phase { step, churn: 0.5 },
        low: Phase { step, churn: 0.0 },
        split: 0.05,
    }
}

#[test]
fn the_path_runs_from_sigma_max_to_sigma_min_then_zero() {
    let s = EdmSettings::FEW_STEP;
    assert!((s.sigma(0) - 5.0).abs() < 1e-12 && (s.sigma(19) - 3e-4).abs() < 1e-15 && s.sigma(20) == 0.0);
    assert!((0..20).all(|i| s.sigma(i + 1) < s.sigma(i)));
    // Heun: two evaluations per step but one on the step to 0.
    assert_eq!(s.evaluations(), 39);
    assert_eq!(EdmSettings::FROM_GUESS.evaluations(), 20);
    assert_eq!(EdmSettings::FROM_GUESS.inpainted_evaluations(8.0), 40);
    assert_eq!(EdmSettings::FROM_GUESS.inpainted_evaluations(0.0), 20);
}

#[test]
fn the_padding_noise_is_the_rms_of_row_5() {
    let mut image = [0.7f32; 48];
    image[40..48].copy_from_slice(&[3.0, -3.0, 3.0, -3.0, 4.0, 0.0, 0.0, 0.0]);
    // (4 x 9 + 16) / 8 = 6.5
    assert!((padding_noise(&image) - 6.5f64.sqrt()).abs() < 1e-12);
}

#[test]
fn bad_settings_and_buffers_are_errors() {
    with_small_net(|net, scratch| {
        let mut image = [0f32; 48];
        let ok = small(Step::Heun, NoiseLevel::Measured);
        for bad in [
            EdmSettings { steps: 0, ..ok },
            EdmSettings { sigma_min: 0.0, ..ok },
            EdmSettings { sigma_max: 0.005, ..ok },
            EdmSettings { rho: f64::NAN, ..ok },
            EdmSettings {
                high: Phase {
                    step: Step::Euler,
                    churn: -1.0,
                },
                ..ok
            },
        ] {
            let r = sample(net, &bad, None, None, &mut NoiseStream::new(1, 0), scratch, &mut image);
            assert!(matches!(r, Err(SampleError::Settings(_))), "{bad:?}");
        }
        let r = sample(
            net,
            &ok,
            None,
            None,
            &mut NoiseStream::new(1, 0),
            &mut scratch[..100],
            &mut image,
        );
        assert!(matches!(
            r,
            Err(SampleError::Length {
                what: "sampler scratch",
                ..
            })
        ));
        let r = sample(
            net,
            &ok,
            Some(&[0.5; 47]),
            None,
            &mut NoiseStream::new(1, 0),
            scratch,
            &mut image,
        );
        assert!(matches!(
            r,
            Err(SampleError::Length {
                what: "start image",
                ..
            })
        ));
        let known = Known {
            values: &[0.5; 40],
            known: &[true; 40],
            guidance: 1.0,
            shift: None,
        };
        let r = sample(
            net,
            &ok,
            None,
            Some(known),
            &mut NoiseStream::new(1, 0),
            scratch,
            &mut image,
        );
        assert!(matches!(
            r,
            Err(SampleError::Length {
                what: "known values",
                ..
            })
        ));
    });
}

/// Three samples drawn together equal each drawn alone from its stream, bit for bit, for
/// every update, both levels, and inpainting with guidance from a start image.
#[test]
fn a_batch_of_samples_equals_the_samples_drawn_one_by_one() {
    with_small_net(|net, scratch| {
        let mut values = [0f32; 48];
        let mut mask = [false; 48];
        for i in [0, 7, 8, 15, 40, 41] {
            values[i] = 0.25;
            mask[i] = true;
        }
        let start: Vec<f32> = (0..48).map(|i| (i % 7) as f32 / 7.0).collect();
        for settings in [
            small(Step::Heun, NoiseLevel::Measured),
            small(Step::Euler, NoiseLevel::Measured),
            small(Step::Heun, NoiseLevel::Nominal),
        ] {
            for (known, from) in [
                (None, None),
                (
                    Some(Known {
                        values: &values,
                        known: &mask,
                        guidance: 2.0,
                        shift: None,
                    }),
                    Some(&start[..]),
                ),
            ] {
                let mut alone = [0f32; 3 * 48];
                for (b, image) in alone.chunks_mut(48).enumerate() {
                    sample(
                        net,
                        &settings,
                        from,
                        known,
                        &mut NoiseStream::new(5, b as u64),
                        scratch,
                        image,
                    )
                    .unwrap();
                }
                let mut streams: Vec<NoiseStream> = (0..3).map(|b| NoiseStream::new(5, b)).collect();
                let mut buffers = vec![0f32; buffers_len(8, 3, known.is_some())];
                let mut together = [0f32; 3 * 48];
                let mut net_scratch = vec![0f32; Ncsnv2::scratch_len(4, 8)];
                let mut score = NetScore {
                    net,
                    scratch: &mut net_scratch,
                };
                let stats = sample_batch(
                    &mut score,
                    &settings,
                    from,
                    known,
                    &mut streams,
                    &mut buffers,
                    &mut together,
                )
                .unwrap();
                let evals = if known.is_some() {
                    settings.inpainted_evaluations(2.0)
                } else {
                    settings.evaluations()
                };
                assert_eq!(stats.evaluations, evals);
                assert!(
                    alone.iter().zip(&together).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{settings:?} guided {}",
                    known.is_some()
                );
                assert_ne!(together[..48], together[48..96]);
                assert!(together.iter().all(|v| (0.0..=1.0).contains(v)), "clamped");
                if known.is_some() {
                    // The known values come back exactly, the padding row included.
                    for image in together.chunks(48) {
                        assert!(mask.iter().zip(&values).zip(image).all(|((&m, &y), &x)| !m || x == y));
                    }
                }
            }
        }
    });
}

/// The measured level is the padding row's noise: with the row held at zero noise the
/// first step removes nothing there, and the level the step uses follows the image, not
/// the path.
#[test]
fn the_measured_level_follows_the_image() {
    with_small_net(|net, scratch| {
        let one = EdmSettings {
            steps: 1,
            sigma_max: 2.0,
            sigma_min: 0.01,
            rho: 5.0,
            level: NoiseLevel::Measured,
            high: Phase {
                step: Step::Euler,
                churn: 0.0,
            },
            low: Phase {
                step: Step::Euler,
                churn: 0.0,
            },
            split: 0.0,
        };
        let nominal = EdmSettings {
            level: NoiseLevel::Nominal,
            ..one
        };
        let (mut a, mut b) = ([0f32; 48], [0f32; 48]);
        sample(net, &one, None, None, &mut NoiseStream::new(2, 0), scratch, &mut a).unwrap();
        sample(net, &nominal, None, None, &mut NoiseStream::new(2, 0), scratch, &mut b).unwrap();
        // One step to 0: x + g e with g measured (about 2 x the rms of 8 normals) or 2.
        assert_ne!(a, b);
    });
}
