//! The C interface called as C calls it (raw pointers), against the `traj-core` facade: every
//! status code it documents, and the same bits as the facade on success.

use std::ffi::CStr;
use std::ptr;

use traj_core::conditioning::{Condition, Ends};
use traj_ffi::traj_status::*;
use traj_ffi::*;

fn zeroed_model() -> traj_model {
    traj_model {
        weights: ptr::null(),
        weights_len: 0,
        crc32: 0,
        ngf: 0,
        nodes: 0,
        train_steps: 0,
    }
}

fn zeroed_traj() -> traj_trajectory {
    let z = [0.0; TRAJ_NODES];
    traj_trajectory {
        t_s: z,
        x_km: z,
        y_km: z,
        vx_km_s: z,
        vy_km_s: z,
    }
}

fn model() -> traj_model {
    let bytes = traj_models::f16_bytes();
    let mut m = zeroed_model();
    assert_eq!(traj_model_init(&mut m, bytes.as_ptr(), bytes.len()), TRAJ_OK);
    m
}

fn bits(t: &traj_trajectory) -> Vec<u64> {
    [t.t_s, t.x_km, t.y_km, t.vx_km_s, t.vy_km_s]
        .iter()
        .flatten()
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn every_status_has_its_own_sentence() {
    let mut seen = std::collections::HashSet::new();
    for code in 0..=14u32 {
        // SAFETY: `traj_error_message` returns a pointer to a static, NUL-terminated string for
        // every status value, valid for the whole program and never written.
        let text = unsafe { CStr::from_ptr(traj_error_message(code)) }
            .to_str()
            .unwrap()
            .to_owned();
        assert!(text.len() > 6 && text != "unknown status code", "{code}: {text}");
        assert!(seen.insert(text), "status {code} repeats a message");
    }
    // SAFETY: as above (unknown values get a static sentence too).
    let unknown = unsafe { CStr::from_ptr(traj_error_message(15)) };
    assert_eq!(unknown.to_str().unwrap(), "unknown status code");
    assert_eq!(traj_version(), 0x00_01_00);
}

#[test]
fn the_model_is_checked_and_bad_files_are_refused() {
    let bytes = traj_models::f16_bytes();
    let m = model();
    let facade = traj_core::Model::from_bytes(bytes).unwrap();
    assert_eq!((m.ngf, m.nodes, m.crc32), (8, 64, facade.crc32()));
    assert_eq!(m.train_steps, facade.header().train_steps);

    let mut out = zeroed_model();
    assert_eq!(
        traj_model_init(ptr::null_mut(), bytes.as_ptr(), bytes.len()),
        TRAJ_ERR_NULL
    );
    assert_eq!(traj_model_init(&mut out, ptr::null(), 0), TRAJ_ERR_NULL);
    assert_eq!(
        traj_model_init(&mut out, bytes.as_ptr(), bytes.len() - 1),
        TRAJ_ERR_WEIGHTS
    );
    // A flipped byte fails the CRC; an odd address fails the alignment check.
    let mut flipped = vec![0u128; bytes.len().div_ceil(16)];
    let view: &mut [u8] = bytemuck_cast(&mut flipped);
    view[..bytes.len()].copy_from_slice(bytes);
    view[1000] ^= 0x40;
    assert_eq!(traj_model_init(&mut out, view.as_ptr(), bytes.len()), TRAJ_ERR_WEIGHTS);
    view[1000] ^= 0x40;
    assert_eq!(traj_model_init(&mut out, view.as_ptr(), bytes.len()), TRAJ_OK);
    let mut shifted = vec![0u128; bytes.len().div_ceil(16) + 1];
    let shifted: &mut [u8] = bytemuck_cast(&mut shifted);
    shifted[1..=bytes.len()].copy_from_slice(bytes);
    assert_eq!(
        traj_model_init(&mut out, shifted[1..].as_ptr(), bytes.len()),
        TRAJ_ERR_WEIGHTS
    );
    // The model is checked again at each use: corrupting the bytes after init is caught.
    let mut copy = zeroed_model();
    assert_eq!(traj_model_init(&mut copy, view.as_ptr(), bytes.len()), TRAJ_OK);
    view[2000] ^= 1;
    let mut scratch = vec![0.0f32; TRAJ_SCRATCH_LEN_NGF8];
    let mut traj = zeroed_traj();
    let s = traj_sample(
        &copy,
        0,
        1,
        0,
        scratch.as_mut_ptr(),
        scratch.len(),
        &mut traj,
        ptr::null_mut(),
    );
    assert_eq!(s, TRAJ_ERR_WEIGHTS);
}

/// The bytes of a u128 vector (16-byte aligned).
fn bytemuck_cast(v: &mut [u128]) -> &mut [u8] {
    let len = v.len() * 16;
    // SAFETY: u128 has no padding and any byte pattern is a valid u8.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<u8>(), len) }
}

#[test]
fn sizes_agree_with_the_facade() {
    let m = model();
    assert_eq!(
        traj_sampler_scratch_len(&m, 0),
        traj_core::Sampler::<64>::scratch_len(traj_core::Method::FewStep, 8)
    );
    assert_eq!(
        traj_sampler_scratch_len(&m, 1),
        traj_core::Sampler::<64>::scratch_len(traj_core::Method::Full, 8)
    );
    assert!(traj_sampler_scratch_len(&m, 0) <= TRAJ_SCRATCH_LEN_NGF8);
    assert_eq!(traj_sampler_scratch_len(&m, 2), 0);
    assert_eq!(traj_sampler_scratch_len(ptr::null(), 0), 0);
    assert_eq!(traj_refiner_workspace_len(), TRAJ_WORKSPACE_LEN);
}

#[test]
fn a_guess_is_the_facade_s_bit_for_bit_and_refines() {
    let m = model();
    let mut scratch = vec![0.0f32; TRAJ_SCRATCH_LEN_NGF8];
    let mut traj = zeroed_traj();
    let mut stats = traj_sample_stats::default();
    let p = scratch.as_mut_ptr();
    assert_eq!(
        traj_sample(
            &m,
            0,
            5,
            2,
            p,
            scratch.len() - 1 - (TRAJ_SCRATCH_LEN_NGF8 - traj_sampler_scratch_len(&m, 0)),
            &mut traj,
            &mut stats
        ),
        TRAJ_ERR_BUFFER_TOO_SMALL
    );
    assert_eq!(
        traj_sample(&m, 7, 5, 2, p, scratch.len(), &mut traj, &mut stats),
        TRAJ_ERR_ARGUMENT
    );
    assert_eq!(
        traj_sample(&m, 0, 5, 2, ptr::null_mut(), 0, &mut traj, &mut stats),
        TRAJ_ERR_NULL
    );
    assert_eq!(
        traj_sample(ptr::null(), 0, 5, 2, p, scratch.len(), &mut traj, &mut stats),
        TRAJ_ERR_NULL
    );
    assert_eq!(
        traj_sample(&m, 0, 5, 2, p, scratch.len(), &mut traj, &mut stats),
        TRAJ_OK
    );
    assert_eq!(stats.evaluations, 39);

    let model = traj_core::Model::from_bytes(traj_models::f16_bytes()).unwrap();
    let mut s2 = vec![0.0f32; TRAJ_SCRATCH_LEN_NGF8];
    let mut sampler = traj_core::Sampler::<64>::new(&model, traj_core::Method::FewStep, &mut s2).unwrap();
    let mut guess = traj_core::Trajectory::<64>::zeroed();
    sampler.guess(5, 2, &mut guess).unwrap();
    let facade: Vec<u64> = guess.as_slice().iter().map(|v| v.to_bits()).collect();
    assert_eq!(bits(&traj), facade);

    let mut drn = 0.0;
    assert_eq!(traj_drn(&traj, &mut drn), TRAJ_OK);
    assert_eq!(drn.to_bits(), guess.drn().unwrap().to_bits());
    let mut changed = false;
    assert_eq!(traj_make_node_times_uniform(&mut traj, &mut changed), TRAJ_OK);
    assert!(changed);
    let mut work = vec![0.0f64; TRAJ_WORKSPACE_LEN];
    let mut outcome = traj_refine_outcome::default();
    assert_eq!(
        traj_refine_keep_endpoints(&mut traj, work.as_mut_ptr(), work.len() - 1, &mut outcome),
        TRAJ_ERR_BUFFER_TOO_SMALL
    );
    assert_eq!(
        traj_refine_keep_endpoints(&mut traj, work.as_mut_ptr(), work.len(), &mut outcome),
        TRAJ_OK
    );
    assert!(outcome.drn <= 1e-10 && outcome.iterations >= 1, "{outcome:?}");
    assert_eq!(traj_drn(&traj, &mut drn), TRAJ_OK);
    assert!(drn <= 1e-10);

    // An all-zero trajectory: its times do not increase, nodes sit at the origin.
    let mut zero = zeroed_traj();
    assert_eq!(traj_drn(&zero, &mut drn), TRAJ_ERR_METRIC);
    assert_eq!(
        traj_refine_keep_endpoints(&mut zero, work.as_mut_ptr(), work.len(), &mut outcome),
        TRAJ_ERR_REFINE
    );
    assert!(outcome.drn.is_nan() && outcome.initial_drn.is_nan());
}

#[test]
fn a_conditioned_guess_checks_its_condition() {
    let m = model();
    let mut scratch = vec![0.0f32; TRAJ_SCRATCH_LEN_NGF8];
    let p = scratch.as_mut_ptr();
    let n = scratch.len();
    let mut traj = zeroed_traj();
    let mut depart = 0.0;
    assert_eq!(traj_mjd2000(2005, 8, 15, 0, 0, 0.0, &mut depart), TRAJ_OK);
    let good = traj_condition {
        depart_mjd2000: depart,
        tof_s: 200.0 * 86_400.0,
        ends: 2,
    };
    let s =
        |c: &traj_condition, t: &mut traj_trajectory| traj_sample_conditioned(&m, 0, c, 3, 1, p, n, t, ptr::null_mut());
    assert_eq!(s(&traj_condition { ends: 3, ..good }, &mut traj), TRAJ_ERR_ARGUMENT);
    assert_eq!(
        s(&traj_condition { tof_s: -1.0, ..good }, &mut traj),
        TRAJ_ERR_CONDITION
    );
    assert_eq!(
        s(
            &traj_condition {
                depart_mjd2000: 40_000.0,
                ..good
            },
            &mut traj
        ),
        TRAJ_ERR_DATE
    );
    assert_eq!(s(&good, &mut traj), TRAJ_OK);

    let mut misses = traj_misses::default();
    assert_eq!(traj_miss_distances(&traj, &good, &mut misses), TRAJ_OK);
    let c = Condition {
        depart_mjd2000: depart,
        tof_s: good.tof_s,
        ends: Ends::Both,
    };
    let mut t = traj_core::Trajectory::<64>::from_rows([traj.t_s, traj.x_km, traj.y_km, traj.vx_km_s, traj.vy_km_s]);
    let expected = t.misses(&c).unwrap();
    assert_eq!(misses.earth_km.to_bits(), expected.earth_km.to_bits());
    assert_eq!(misses.mars_km.to_bits(), expected.mars_km.to_bits());
    // A non-finite end, or one so far out that its distance overflows, is refused rather than
    // reported as a NaN or infinite miss.
    for bad in [f64::NAN, f64::INFINITY, 1e308] {
        let mut far = traj;
        far.x_km[0] = bad;
        far.y_km[0] = bad;
        let mut out = traj_misses::default();
        assert_eq!(traj_miss_distances(&far, &good, &mut out), TRAJ_ERR_METRIC, "{bad}");
        assert_eq!(out, traj_misses::default(), "written on an error");
    }

    let mut work = vec![0.0f64; TRAJ_WORKSPACE_LEN];
    let mut outcome = traj_refine_outcome::default();
    assert_eq!(
        traj_refine_ephemeris(
            &mut traj,
            40_000.0,
            good.tof_s,
            work.as_mut_ptr(),
            work.len(),
            &mut outcome
        ),
        TRAJ_ERR_DATE
    );
    assert_eq!(
        traj_refine_ephemeris(
            &mut traj,
            depart,
            good.tof_s,
            work.as_mut_ptr(),
            work.len(),
            &mut outcome
        ),
        TRAJ_OK
    );
    let mut refiner_work = vec![0.0; TRAJ_WORKSPACE_LEN];
    let mut refiner = traj_core::Refiner::<64>::new(&mut refiner_work).unwrap();
    let o = refiner
        .refine(
            &mut t,
            traj_core::corrector::Boundary::Ephemeris {
                depart_mjd2000: depart,
                tof_s: good.tof_s,
            },
        )
        .unwrap();
    assert_eq!(
        (outcome.iterations, outcome.drn.to_bits()),
        (o.iterations, o.drn.to_bits())
    );
}

#[test]
fn dates_ephemeris_lambert_and_unscaling() {
    let mut mjd = f64::NAN;
    assert_eq!(traj_mjd2000(2000, 1, 1, 12, 0, 0.0, &mut mjd), TRAJ_OK);
    assert_eq!(mjd, 0.5);
    assert_eq!(traj_mjd2000(2000, 13, 1, 0, 0, 0.0, &mut mjd), TRAJ_ERR_DATE);
    assert_eq!(traj_mjd2000(2000, 1, 1, 0, 0, 0.0, ptr::null_mut()), TRAJ_ERR_NULL);

    let (mut r, mut v) = ([0.0; 2], [0.0; 2]);
    assert_eq!(traj_ephemeris(1, 2_000.0, r.as_mut_ptr(), v.as_mut_ptr()), TRAJ_OK);
    let s = traj_core::ephemeris::state(traj_core::ephemeris::Body::Mars, 2_000.0)
        .unwrap()
        .planar_km();
    assert_eq!((r, v), ([s.r.x, s.r.y], [s.v.x, s.v.y]));
    assert_eq!(
        traj_ephemeris(2, 2_000.0, r.as_mut_ptr(), v.as_mut_ptr()),
        TRAJ_ERR_ARGUMENT
    );
    assert_eq!(traj_ephemeris(0, 1e6, r.as_mut_ptr(), v.as_mut_ptr()), TRAJ_ERR_DATE);

    let mu = traj_core::constants::MU_SUN_KM3_S2;
    let (r1, r2) = ([1.496e8, 0.0], [0.0, 2.28e8]);
    let (mut v1, mut v2) = ([0.0; 2], [0.0; 2]);
    assert_eq!(
        traj_lambert(
            r1.as_ptr(),
            r2.as_ptr(),
            200.0 * 86_400.0,
            mu,
            0,
            v1.as_mut_ptr(),
            v2.as_mut_ptr()
        ),
        TRAJ_OK
    );
    let sol = traj_core::lambert::solve(
        traj_core::Vec2::new(r1[0], r1[1]),
        traj_core::Vec2::new(r2[0], r2[1]),
        200.0 * 86_400.0,
        mu,
        traj_core::lambert::Direction::Prograde,
    )
    .unwrap();
    assert_eq!((v1, v2), ([sol.v1.x, sol.v1.y], [sol.v2.x, sol.v2.y]));
    assert_eq!(
        traj_lambert(r1.as_ptr(), r1.as_ptr(), 1e6, mu, 0, v1.as_mut_ptr(), v2.as_mut_ptr()),
        TRAJ_ERR_ARGUMENT
    );
    assert_eq!(
        traj_lambert(r1.as_ptr(), r2.as_ptr(), 1e6, mu, 9, v1.as_mut_ptr(), v2.as_mut_ptr()),
        TRAJ_ERR_ARGUMENT
    );
    assert_eq!(
        traj_lambert(ptr::null(), r2.as_ptr(), 1e6, mu, 0, v1.as_mut_ptr(), v2.as_mut_ptr()),
        TRAJ_ERR_NULL
    );

    let m = model();
    let image = vec![0.5f32; 6 * TRAJ_NODES];
    let mut traj = zeroed_traj();
    assert_eq!(
        traj_unscale(&m, image.as_ptr(), image.len() - 1, &mut traj),
        TRAJ_ERR_BUFFER_TOO_SMALL
    );
    assert_eq!(traj_unscale(&m, image.as_ptr(), image.len(), &mut traj), TRAJ_OK);
    let scaling = traj_core::Model::from_bytes(traj_models::f16_bytes())
        .unwrap()
        .header()
        .scaling;
    let mid = |r: usize| 0.5 * (scaling.ranges[r].min + scaling.ranges[r].max);
    assert!((traj.x_km[0] - mid(1)).abs() < 1.0, "{} vs {}", traj.x_km[0], mid(1));
}
