//! The C interface's entry points as a C caller can misuse them: null pointers, wrong buffer
//! lengths, out-of-range codes, and arbitrary f64 values (NaN, infinities, zero, subnormal,
//! huge) in every number and in every entry of a trajectory. Each call returns one of the
//! documented status codes and, on `TRAJ_OK`, writes finite values; none panics (a panic
//! aborts, which libFuzzer reports) or hangs.
//!
//! The first byte picks the entry point; the rest are its arguments. Trajectories are near
//! transfers (the polar-interpolation guess between Earth and Mars for a departure and time of
//! flight taken from the input) with input-chosen entries overwritten, so that the corrector
//! gets past its input checks; weight files come whole from the input, with the CRC-32
//! recomputed when a flag bit asks, so that mutations reach the checks behind it.
#![no_main]

use core::ptr;

use libfuzzer_sys::fuzz_target;
use traj_core::conditioning::polar_state;
use traj_core::ephemeris::{self, Body};
use traj_ffi::*;

/// The input as a stream of arguments; zeros once it runs out.
struct Args<'a>(&'a [u8]);

impl Args<'_> {
    fn byte(&mut self) -> u8 {
        let Some((&b, rest)) = self.0.split_first() else {
            return 0;
        };
        self.0 = rest;
        b
    }

    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }

    fn f64(&mut self) -> f64 {
        let mut b = [0u8; 8];
        b.iter_mut().for_each(|v| *v = self.byte());
        f64::from_le_bytes(b)
    }

    /// A finite value in `[lo, hi]` from 16 bits of input.
    fn within(&mut self, lo: f64, hi: f64) -> f64 {
        let u = f64::from(u16::from_le_bytes([self.byte(), self.byte()])) / f64::from(u16::MAX);
        lo + (hi - lo) * u
    }
}

fn check(status: traj_status) -> traj_status {
    assert!((status as u32) <= 14, "undocumented status {status:?}");
    assert!(!traj_error_message(status as u32).is_null());
    status
}

fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn rows(t: &traj_trajectory) -> [&[f64; TRAJ_NODES]; 5] {
    [&t.t_s, &t.x_km, &t.y_km, &t.vx_km_s, &t.vy_km_s]
}

/// A near transfer for a departure of `depart` (MJD2000) and `tof_s`, with up to 8 entries
/// overwritten by arbitrary values. Falls back to zeros if the dates are outside the ephemeris.
fn trajectory(a: &mut Args, depart: f64, tof_s: f64) -> traj_trajectory {
    let mut t = traj_trajectory {
        t_s: [0.0; TRAJ_NODES],
        x_km: [0.0; TRAJ_NODES],
        y_km: [0.0; TRAJ_NODES],
        vx_km_s: [0.0; TRAJ_NODES],
        vy_km_s: [0.0; TRAJ_NODES],
    };
    if let (Ok(e), Ok(m)) = (
        ephemeris::state(Body::Earth, depart),
        ephemeris::state(Body::Mars, depart + tof_s / 86_400.0),
    ) {
        let (r1, r2) = (e.planar_km().r, m.planar_km().r);
        for k in 0..TRAJ_NODES {
            let s = k as f64 / (TRAJ_NODES - 1) as f64;
            let p = polar_state(r1, r2, tof_s, s);
            t.t_s[k] = s * tof_s;
            (t.x_km[k], t.y_km[k], t.vx_km_s[k], t.vy_km_s[k]) = (p.r.x, p.r.y, p.v.x, p.v.y);
        }
    }
    for _ in 0..a.byte() % 9 {
        let (row, node, value) = (a.byte() % 5, usize::from(a.byte()) % TRAJ_NODES, a.f64());
        match row {
            0 => t.t_s[node] = value,
            1 => t.x_km[node] = value,
            2 => t.y_km[node] = value,
            3 => t.vx_km_s[node] = value,
            _ => t.vy_km_s[node] = value,
        }
    }
    t
}

fuzz_target!(|data: &[u8]| {
    let mut a = Args(data);
    let op = a.byte();
    let null = a.byte();
    match op % 8 {
        0 => {
            // traj_model_init on the rest of the input, 16-byte aligned; then every model call.
            let rest = a.0;
            let mut storage = vec![0u8; rest.len() + 16];
            let skip = storage.as_ptr().align_offset(16);
            let file = &mut storage[skip..skip + rest.len()];
            file.copy_from_slice(rest);
            if null & 1 != 0 && file.len() >= 4 {
                let n = file.len() - 4;
                let crc = traj_core::weights::crc::crc32(&file[..n]);
                file[n..].copy_from_slice(&crc.to_le_bytes());
            }
            let mut model = traj_model {
                weights: ptr::null(),
                weights_len: 0,
                crc32: 0,
                ngf: 0,
                nodes: 0,
                train_steps: 0,
            };
            let out = if null & 2 != 0 {
                ptr::null_mut()
            } else {
                &mut model as *mut _
            };
            let status = check(traj_model_init(out, file.as_ptr(), file.len()));
            if status != traj_status::TRAJ_OK {
                return;
            }
            assert!(!out.is_null() && model.nodes as usize == TRAJ_NODES);
            for method in 0..3 {
                let len = traj_sampler_scratch_len(&model, method);
                assert_eq!(len == 0, method == 2);
                // One value short: refused before any evaluation.
                let mut scratch = vec![0f32; len.saturating_sub(1)];
                let mut guess = trajectory(&mut a, 0.0, 0.0);
                let s = check(traj_sample(
                    &model,
                    method,
                    7,
                    0,
                    scratch.as_mut_ptr(),
                    scratch.len(),
                    &mut guess,
                    ptr::null_mut(),
                ));
                assert_ne!(s, traj_status::TRAJ_OK);
            }
            let image = vec![0.5f32; 6 * TRAJ_NODES];
            let mut traj = trajectory(&mut a, 0.0, 0.0);
            if check(traj_unscale(&model, image.as_ptr(), image.len(), &mut traj)) == traj_status::TRAJ_OK {
                assert!(rows(&traj).iter().all(|r| finite(&r[..])));
            }
        }
        1 => {
            // The checks of a trajectory, against a condition.
            let (depart, tof_s) = (a.within(-2_000.0, 20_000.0), a.within(1.0e6, 4.0e7));
            let mut traj = trajectory(&mut a, depart, tof_s);
            let condition = traj_condition {
                depart_mjd2000: if null & 4 != 0 { a.f64() } else { depart },
                tof_s: if null & 8 != 0 { a.f64() } else { tof_s },
                ends: a.u32() % 4,
            };
            let mut drn = f64::NAN;
            let d = if null & 1 != 0 {
                ptr::null_mut()
            } else {
                &mut drn as *mut f64
            };
            if check(traj_drn(&traj, d)) == traj_status::TRAJ_OK {
                assert!(drn.is_finite() && drn >= 0.0);
            }
            let mut misses = traj_misses::default();
            if check(traj_miss_distances(&traj, &condition, &mut misses)) == traj_status::TRAJ_OK {
                assert!(finite(&[misses.earth_km, misses.mars_km, misses.tof_error_s]));
            }
            let mut changed = false;
            let c = if null & 2 != 0 {
                ptr::null_mut()
            } else {
                &mut changed as *mut bool
            };
            check(traj_make_node_times_uniform(&mut traj, c));
        }
        2 | 3 => {
            // Refinement, either boundary, with a workspace of the right length or not.
            let (depart, tof_s) = (a.within(-2_000.0, 20_000.0), a.within(1.0e6, 4.0e7));
            let mut traj = trajectory(&mut a, depart, tof_s);
            let len = if null & 1 != 0 {
                usize::from(a.byte()) * 32
            } else {
                traj_refiner_workspace_len()
            };
            let mut work = vec![0f64; len];
            let mut outcome = traj_refine_outcome::default();
            let o = if null & 2 != 0 {
                ptr::null_mut()
            } else {
                &mut outcome as *mut _
            };
            let w = if null & 4 != 0 {
                ptr::null_mut()
            } else {
                work.as_mut_ptr()
            };
            let status = if op % 8 == 2 {
                traj_refine_keep_endpoints(&mut traj, w, len, o)
            } else {
                let (d, t) = if null & 8 != 0 {
                    (a.f64(), a.f64())
                } else {
                    (depart, tof_s)
                };
                traj_refine_ephemeris(&mut traj, d, t, w, len, o)
            };
            if check(status) == traj_status::TRAJ_OK {
                assert!(rows(&traj).iter().all(|r| finite(&r[..])));
                assert!(outcome.drn.is_finite() || o.is_null());
            }
        }
        4 => {
            let (year, month, day, hour, minute, second) =
                (a.u32() as i32, a.byte(), a.byte(), a.byte(), a.byte(), a.f64());
            let mut out = f64::NAN;
            let p = if null & 1 != 0 {
                ptr::null_mut()
            } else {
                &mut out as *mut f64
            };
            if check(traj_mjd2000(year, month, day, hour, minute, second, p)) == traj_status::TRAJ_OK {
                assert!(out.is_finite());
            }
        }
        5 => {
            let (body, mjd) = (a.u32() % 3, a.f64());
            let (mut r, mut v) = ([f64::NAN; 2], [f64::NAN; 2]);
            let rp = if null & 1 != 0 { ptr::null_mut() } else { r.as_mut_ptr() };
            if check(traj_ephemeris(body, mjd, rp, v.as_mut_ptr())) == traj_status::TRAJ_OK {
                assert!(finite(&r) && finite(&v));
            }
        }
        6 => {
            let (r1, r2) = ([a.f64(), a.f64()], [a.f64(), a.f64()]);
            let (tof_s, mu, direction) = (a.f64(), a.f64(), a.u32() % 3);
            let (mut v1, mut v2) = ([f64::NAN; 2], [f64::NAN; 2]);
            let p = if null & 1 != 0 { ptr::null() } else { r1.as_ptr() };
            if check(traj_lambert(
                p,
                r2.as_ptr(),
                tof_s,
                mu,
                direction,
                v1.as_mut_ptr(),
                v2.as_mut_ptr(),
            )) == traj_status::TRAJ_OK
            {
                assert!(finite(&v1) && finite(&v2));
            }
        }
        _ => {
            assert!(!traj_error_message(a.u32()).is_null());
            assert_ne!(traj_version(), 0);
        }
    }
});
