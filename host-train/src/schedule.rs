//! Noise levels and the annealed Langevin schedule (Song and Ermon 2020, the paper's configuration).
//!
//! Noise levels are geometric from `sigma_max` down to `sigma_min` (scaled units of the
//! [0, 1] image): `sigma_i = sigma_max * (sigma_min / sigma_max)^(i / (L - 1))`, i = 0..L-1.
//! The authors' configurations share the ratio 1.0270 between neighbours.
//!
//! The levels themselves are traj-core's [`traj_core::weights::Schedule::sigma`], the one
//! definition that the weight files' readers (the core samplers, the firmware) use too, so
//! that training, the tch sampler and the exported model see the same f64 values. The tests
//! keep the formula in std's `ln` and `exp` as an independent check of it.

use serde::{Deserialize, Serialize};

/// Geometric noise levels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseSchedule {
    /// Largest noise level sigma_1 (scaled units).
    pub sigma_max: f64,
    /// Smallest noise level sigma_L (scaled units).
    pub sigma_min: f64,
    /// Number of levels L (>= 2).
    pub levels: usize,
}

impl NoiseSchedule {
    /// The authors' defaults per node count: n = 64: (10, 0.01, 260); n = 256: (19, 0.01,
    /// 284); n = 1024: (38, 0.01, 310); n = 16: sigma_1 = 5 with the same ratio (L = 234);
    /// other n: sigma_1 = 10 at the ratio of n = 64.
    pub fn paper(nodes: usize) -> Self {
        let (sigma_max, levels) = match nodes {
            16 => (5.0, 234),
            64 => (10.0, 260),
            256 => (19.0, 284),
            1024 => (38.0, 310),
            _ => (10.0, 260),
        };
        NoiseSchedule {
            sigma_max,
            sigma_min: 0.01,
            levels,
        }
    }

    /// The L noise levels, largest first (at least 2), from traj-core's
    /// [`traj_core::weights::Schedule::sigma`] (module docs).
    pub fn sigmas(&self) -> Vec<f64> {
        // No schedule this long fits in memory; the saturation only keeps the conversion total.
        let levels = u32::try_from(self.levels.max(2)).unwrap_or(u32::MAX);
        let geometric = traj_core::weights::Schedule {
            sigma_max: self.sigma_max,
            sigma_min: self.sigma_min,
            levels,
            // Not read by `sigma`: the levels depend on the three fields above only.
            steps_per_level: 1,
            eps: 1.0,
            denoise: false,
        };
        (0..levels).filter_map(|i| geometric.sigma(i)).collect()
    }

    /// The ratio between neighbouring levels, sigma_i / sigma_{i+1}.
    pub fn ratio(&self) -> f64 {
        (self.sigma_max / self.sigma_min).powf(1.0 / (self.levels.max(2) - 1) as f64)
    }

    /// Checks that the schedule is usable.
    pub fn validate(&self) -> Result<(), ScheduleError> {
        if !(self.sigma_max.is_finite()
            && self.sigma_min.is_finite()
            && self.sigma_min > 0.0
            && self.sigma_max > self.sigma_min)
        {
            return Err(ScheduleError::Range {
                sigma_min: self.sigma_min,
                sigma_max: self.sigma_max,
            });
        }
        if self.levels < 2 {
            return Err(ScheduleError::TooFewLevels(self.levels));
        }
        Ok(())
    }
}

/// A noise schedule that cannot be used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScheduleError {
    /// Not `0 < sigma_min < sigma_max`, both finite (scaled units).
    Range {
        /// The smallest level.
        sigma_min: f64,
        /// The largest level.
        sigma_max: f64,
    },
    /// Fewer than 2 levels.
    TooFewLevels(usize),
}

impl std::fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ScheduleError::Range { sigma_min, sigma_max } => {
                write!(
                    f,
                    "noise levels need 0 < sigma_min < sigma_max, got {sigma_min} and {sigma_max}"
                )
            }
            ScheduleError::TooFewLevels(l) => write!(f, "need at least 2 noise levels, got {l}"),
        }
    }
}

impl std::error::Error for ScheduleError {}

/// Annealed Langevin dynamics: for each level i, `alpha_i = eps sigma_i^2 / sigma_L^2` and
/// `steps_per_level` updates `x += alpha_i s(x, sigma_i) + sqrt(2 alpha_i) z`; then, if
/// `denoise`, one step `x += sigma_L^2 s(x, sigma_L)`; x starts uniform in [0, 1] and ends
/// clamped to [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LangevinConfig {
    /// Updates per noise level (T; the paper: 5).
    pub steps_per_level: usize,
    /// Step size constant eps (the paper: 1.00098684e-5).
    pub eps: f64,
    /// Whether to finish with the denoising step.
    pub denoise: bool,
}

impl Default for LangevinConfig {
    fn default() -> Self {
        LangevinConfig {
            steps_per_level: 5,
            eps: 1.000_986_84e-5,
            denoise: true,
        }
    }
}

impl LangevinConfig {
    /// Score evaluations per sample for `levels` noise levels: L T (+ 1 with denoising);
    /// 1,301 for the paper's 64-node schedule.
    pub fn evaluations(&self, levels: usize) -> usize {
        levels * self.steps_per_level + usize::from(self.denoise)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The levels in std's `ln` and `exp` (the platform's libm), an independent evaluation of
    /// the formula that traj-core writes with the `libm` crate.
    fn std_sigmas(s: &NoiseSchedule) -> Vec<f64> {
        let l = s.levels.max(2);
        let ratio = (s.sigma_min / s.sigma_max).ln() / (l - 1) as f64;
        (0..l).map(|i| s.sigma_max * (ratio * i as f64).exp()).collect()
    }

    /// The shipped model's schedule, the paper's, and 300 drawn ones (sigma_min 1e-4 to 0.1,
    /// sigma_max / sigma_min 1.26 to 1.3e4, L 2 to 1201).
    fn schedules() -> (Vec<NoiseSchedule>, Vec<NoiseSchedule>) {
        let view =
            traj_core::weights::WeightsView::from_bytes(traj_models::f16_bytes()).expect("the shipped model loads");
        let h = view.header();
        let shipped = NoiseSchedule {
            sigma_max: h.schedule.sigma_max,
            sigma_min: h.schedule.sigma_min,
            levels: h.schedule.levels as usize,
        };
        let mut used = vec![shipped];
        used.extend([16, 64, 256, 1024, 100].map(NoiseSchedule::paper));
        let mut state = 9u64;
        let mut uniform = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let drawn = (0..300)
            .map(|_| {
                let sigma_min = 10f64.powf(-4.0 + 3.0 * uniform());
                let sigma_max = sigma_min * 10f64.powf(0.1 + 4.0 * uniform());
                let levels = 2 + (uniform() * 1200.0) as usize;
                NoiseSchedule {
                    sigma_max,
                    sigma_min,
                    levels,
                }
            })
            .collect();
        (used, drawn)
    }

    /// The `libm` crate's and the platform's `ln` and `exp` are each within an ulp or so but not
    /// correctly rounded, so the two evaluations are not bitwise equal (about one level in ten
    /// differs in its last bits). The difference is bounded: an error of a few ulps in
    /// `ratio = ln(q) / (L - 1)` (`q = sigma_min / sigma_max`) is one of a few ulps in
    /// `x = i ratio`, which `exp` turns into `|x| <= |ln q|` times that relative error in the
    /// level; so `|core - std| <= (3 |ln q| + 3) ulp`. What training and the tch sampler
    /// compute from the levels in f32 (the sigma tensor, the step `eps sigma_i^2 / sigma_L^2`
    /// and its noise scale) is bitwise the same for the shipped and the paper's schedules.
    #[test]
    fn core_levels_agree_with_std_maths_to_a_few_ulps_and_bitwise_in_f32() {
        let (used, drawn) = schedules();
        let eps = LangevinConfig::default().eps;
        for s in used.iter().chain(&drawn) {
            let (core, host) = (s.sigmas(), std_sigmas(s));
            assert_eq!(core.len(), host.len());
            let bound = (3.0 * (s.sigma_min / s.sigma_max).ln().abs() + 3.0) * f64::EPSILON;
            for (c, h) in core.iter().zip(&host) {
                assert!((c - h).abs() <= bound * h, "{s:?}: {c:e} vs {h:e}");
            }
        }
        for s in &used {
            let (core, host) = (s.sigmas(), std_sigmas(s));
            let f32s = |v: &[f64]| -> Vec<[u32; 3]> {
                let last = v[v.len() - 1];
                v.iter()
                    .map(|&sigma| {
                        let alpha = eps * sigma * sigma / (last * last);
                        [sigma as f32, alpha as f32, (2.0 * alpha).sqrt() as f32].map(f32::to_bits)
                    })
                    .collect()
            };
            assert_eq!(f32s(&core), f32s(&host), "{s:?}");
        }
    }

    #[test]
    fn paper_schedules() {
        for n in [16, 64, 256, 1024] {
            let s = NoiseSchedule::paper(n);
            s.validate().unwrap();
            let sig = s.sigmas();
            assert_eq!(sig.len(), s.levels);
            assert!((sig[0] - s.sigma_max).abs() < 1e-12 && (sig[s.levels - 1] - 0.01).abs() < 1e-14);
            assert!((s.ratio() - 1.0270).abs() < 6e-4, "{n}: {}", s.ratio());
        }
        assert_eq!(LangevinConfig::default().evaluations(260), 1301);
    }

    #[test]
    fn bad_schedules_are_rejected() {
        assert_eq!(
            NoiseSchedule {
                sigma_max: 1.0,
                sigma_min: 2.0,
                levels: 10
            }
            .validate(),
            Err(ScheduleError::Range {
                sigma_min: 2.0,
                sigma_max: 1.0
            })
        );
        assert_eq!(
            NoiseSchedule {
                sigma_max: 1.0,
                sigma_min: 0.1,
                levels: 1
            }
            .validate(),
            Err(ScheduleError::TooFewLevels(1))
        );
        assert!(
            NoiseSchedule {
                sigma_max: f64::NAN,
                sigma_min: 0.1,
                levels: 10
            }
            .validate()
            .is_err()
        );
    }
}
