//! The tch sampler of the module docs of `sample` (feature `torch`).

use std::fmt;
use std::time::Instant;

use tch::{Device, Kind, Tensor};

pub use super::noise::{NoiseSource, PortableNoise, PortableStream, TchNoise};

use crate::dataset::Scaling;
use crate::model::Ncsnv2;
use crate::model::ncsnv2::{CHANNELS, ROWS};
use crate::schedule::{LangevinConfig, NoiseSchedule};

/// Which noise levels of the full schedule the sampler visits (always largest first).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum Levels {
    /// All L levels (the paper).
    #[default]
    All,
    /// Levels `0, k, 2k, ...` and always the last (smallest) one, `L - 1`.
    Every(usize),
    /// These level indices (0-based, strictly increasing, each below L).
    Indices(Vec<usize>),
}

impl Levels {
    /// The level indices for a schedule of `total` levels.
    pub fn resolve(&self, total: usize) -> Result<Vec<usize>, SampleError> {
        match self {
            Levels::All => Ok((0..total).collect()),
            Levels::Every(0) => Err(SampleError::Config("levels-every must be at least 1".into())),
            Levels::Every(k) => {
                let mut v: Vec<usize> = (0..total).step_by(*k).collect();
                if total > 0 && v.last() != Some(&(total - 1)) {
                    v.push(total - 1);
                }
                Ok(v)
            }
            Levels::Indices(v) => {
                if v.windows(2).any(|w| w[0] >= w[1]) {
                    return Err(SampleError::Config(format!(
                        "level indices must be strictly increasing, got {v:?}"
                    )));
                }
                if let Some(&bad) = v.iter().find(|&&i| i >= total) {
                    return Err(SampleError::Config(format!(
                        "level index {bad} is out of range for {total} levels"
                    )));
                }
                Ok(v.clone())
            }
        }
    }
}

/// Which states of one sample to record ("denoising snapshots").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SnapshotConfig {
    /// The sample within the batch (for [`generate`]: within the whole run).
    pub sample: usize,
    /// Record after every `every`-th visited level (1 = each level).
    pub every: usize,
}

/// Everything the sampler needs besides the score, the shape and the noise.
#[derive(Clone, Debug, PartialEq)]
pub struct SamplerConfig {
    /// The full schedule sigma_1 > ... > sigma_L (scaled units); sigma_L sets the step sizes.
    pub sigmas: Vec<f64>,
    /// T, eps and the denoising step.
    pub langevin: LangevinConfig,
    /// The visited levels.
    pub levels: Levels,
    /// Optional snapshots of one sample.
    pub snapshots: Option<SnapshotConfig>,
    /// Entries held at known values for every sample of the batch (inpainting), if any.
    pub known: Option<KnownEntries>,
}

/// Known entries of the scaled image `[6, n]` (f32 values, scaled units), the same for every
/// sample: `values[i]` is used where `known[i]`. Built by
/// `traj_core::conditioning::known_entries` for a departure date and time of flight.
#[derive(Clone, Debug, PartialEq)]
pub struct KnownEntries {
    /// The values, `[6, n]` row-major.
    pub values: Vec<f32>,
    /// Where they hold, `[6, n]`.
    pub known: Vec<bool>,
    /// Reconstruction-guidance weight (0 = replacement only); `traj_core::langevin::Known`.
    pub guidance: f32,
}

impl SamplerConfig {
    /// All levels of `schedule` with `langevin`, no snapshots.
    pub fn new(schedule: &NoiseSchedule, langevin: LangevinConfig) -> Self {
        SamplerConfig {
            sigmas: schedule.sigmas(),
            langevin,
            levels: Levels::All,
            snapshots: None,
            known: None,
        }
    }

    /// Checks the configuration and returns the visited level indices.
    pub fn visited_levels(&self) -> Result<Vec<usize>, SampleError> {
        let s = &self.sigmas;
        if s.is_empty() || s.iter().any(|v| !(v.is_finite() && *v > 0.0)) || s.windows(2).any(|w| w[0] <= w[1]) {
            return Err(SampleError::Config(
                "sigmas must be finite, positive and strictly decreasing".into(),
            ));
        }
        let eps = self.langevin.eps;
        if !(eps.is_finite() && eps > 0.0) {
            return Err(SampleError::Config(format!(
                "eps must be finite and positive, got {eps}"
            )));
        }
        if let Some(snap) = self.snapshots
            && snap.every == 0
        {
            return Err(SampleError::Config("snapshot interval must be at least 1".into()));
        }
        self.levels.resolve(s.len())
    }

    /// Score evaluations per sample: `LangevinConfig::evaluations(visited levels)`.
    pub fn evaluations(&self) -> Result<usize, SampleError> {
        Ok(self.langevin.evaluations(self.visited_levels()?.len()))
    }

    /// Number of snapshots recorded (0 without snapshots): the start `x0`, the state after
    /// every `every`-th visited level and after the last visited level, and the final
    /// (denoised, clamped) output.
    pub fn snapshot_count(&self) -> Result<usize, SampleError> {
        let levels = self.visited_levels()?.len();
        Ok(match self.snapshots {
            None => 0,
            Some(s) => 2 + (0..levels).filter(|&li| snapshot_after(li, levels, s.every)).count(),
        })
    }

    /// One label per snapshot, in the order [`SamplerConfig::snapshot_count`] counts them:
    /// "start (uniform)", "after sigma = S (level I)" for each recorded level, and "output
    /// (denoised, clamped)"; empty without snapshots.
    pub fn snapshot_labels(&self) -> Result<Vec<String>, SampleError> {
        let visited = self.visited_levels()?;
        let Some(s) = self.snapshots else { return Ok(Vec::new()) };
        let mut labels = vec!["start (uniform)".to_string()];
        for (li, &level) in visited.iter().enumerate() {
            if snapshot_after(li, visited.len(), s.every) {
                let sigma = self.sigmas[level];
                let shown = if sigma >= 0.1 {
                    format!("{sigma:.2}")
                } else {
                    format!("{sigma:.2e}")
                };
                labels.push(format!("after sigma = {shown} (level {level})"));
            }
        }
        labels.push(
            if self.langevin.denoise {
                "output (denoised, clamped)"
            } else {
                "output (clamped)"
            }
            .into(),
        );
        Ok(labels)
    }
}

fn snapshot_after(li: usize, levels: usize, every: usize) -> bool {
    (li + 1).is_multiple_of(every) || li + 1 == levels
}

/// Why sampling failed.
#[derive(Debug, Clone, PartialEq)]
pub enum SampleError {
    /// The configuration is unusable (the message says why).
    Config(String),
    /// x held NaN or infinity after an update.
    NonFinite {
        /// Level index in the full schedule (0 = largest sigma).
        level: usize,
        /// That level's sigma.
        sigma: f64,
        /// Langevin step within the level (0-based); `None` for the denoising step.
        step: Option<usize>,
    },
    /// Ctrl-C was pressed ([`crate::interrupt`]).
    Interrupted,
}

impl fmt::Display for SampleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SampleError::Config(m) => write!(f, "sampler configuration: {m}"),
            SampleError::Interrupted => write!(f, "{}", crate::interrupt::Interrupted),
            SampleError::NonFinite {
                level,
                sigma,
                step: Some(t),
            } => {
                write!(
                    f,
                    "NaN or infinity in x at noise level {level} (sigma {sigma:.6e}), Langevin step {t}"
                )
            }
            SampleError::NonFinite {
                level,
                sigma,
                step: None,
            } => {
                write!(
                    f,
                    "NaN or infinity in x after the denoising step (level {level}, sigma {sigma:.6e})"
                )
            }
        }
    }
}

impl std::error::Error for SampleError {}

/// What one batch produced.
#[derive(Debug)]
pub struct Sampled {
    /// The samples, `[B, 1, 6, n]`, clamped to [0, 1] (scaled units).
    pub x: Tensor,
    /// The snapshots of the chosen sample, `[S, 1, 6, n]` (unclamped except the last, which is
    /// the output), if requested; see [`SamplerConfig::snapshot_count`].
    pub snapshots: Option<Tensor>,
    /// Score evaluations per sample (the number of calls of the score function).
    pub evaluations: usize,
}

/// Progress after each visited level: `(visited so far, visited in all)`.
pub type LevelProgress<'a> = &'a mut dyn FnMut(usize, usize);

/// Annealed Langevin dynamics for a batch of `batch` images `[1, 6, nodes]` on `device`
/// (see the module description). `score(x [B,1,6,n], sigma [B]) -> [B,1,6,n]`.
pub fn annealed_langevin(
    score: &mut dyn FnMut(&Tensor, &Tensor) -> Tensor,
    batch: i64,
    nodes: i64,
    device: Device,
    cfg: &SamplerConfig,
    noise: &mut dyn NoiseSource,
) -> Result<Sampled, SampleError> {
    annealed_langevin_with_progress(score, batch, nodes, device, cfg, noise, &mut |_, _| {})
}

fn check_finite(x: &Tensor, level: usize, sigma: f64, step: Option<usize>) -> Result<(), SampleError> {
    if x.isfinite().all().int64_value(&[]) == 0 {
        return Err(SampleError::NonFinite { level, sigma, step });
    }
    Ok(())
}

/// [`annealed_langevin`] with a callback after each visited level.
pub fn annealed_langevin_with_progress(
    score: &mut dyn FnMut(&Tensor, &Tensor) -> Tensor,
    batch: i64,
    nodes: i64,
    device: Device,
    cfg: &SamplerConfig,
    noise: &mut dyn NoiseSource,
    progress: LevelProgress<'_>,
) -> Result<Sampled, SampleError> {
    let visited = cfg.visited_levels()?;
    if batch < 1 || nodes < 1 {
        return Err(SampleError::Config(format!(
            "batch and nodes must be positive, got {batch} and {nodes}"
        )));
    }
    if let Some(s) = cfg.snapshots
        && s.sample as i64 >= batch
    {
        return Err(SampleError::Config(format!(
            "snapshot sample {} is outside the batch of {batch}",
            s.sample
        )));
    }
    let _guard = tch::no_grad_guard();
    let shape = [batch, CHANNELS, ROWS, nodes];
    let opts = (Kind::Float, device);
    let last = cfg.sigmas.len() - 1;
    let sigma_l = cfg.sigmas[last];
    let eps = cfg.langevin.eps;
    let mut evaluations = 0usize;
    let mut snaps: Vec<Tensor> = Vec::new();
    let snap = |x: &Tensor, snaps: &mut Vec<Tensor>| {
        if let Some(s) = cfg.snapshots {
            snaps.push(x.narrow(0, s.sample as i64, 1).copy());
        }
    };

    let known = match &cfg.known {
        None => None,
        Some(k) => {
            let len = (ROWS * nodes) as usize;
            if k.values.len() != len || k.known.len() != len {
                return Err(SampleError::Config(format!(
                    "known entries hold {} values and {} flags, {len} needed (6 x {nodes})",
                    k.values.len(),
                    k.known.len()
                )));
            }
            let image = [1, CHANNELS, ROWS, nodes];
            Some((
                Tensor::from_slice(&k.values).view(image).to_device(device),
                Tensor::from_slice(&k.known).view(image).to_device(device),
                k.guidance,
            ))
        }
    };
    let mut x = noise.uniform(&shape).to_kind(Kind::Float).to_device(device);
    assert_eq!(x.size(), shape, "NoiseSource::uniform returned the wrong shape");
    snap(&x, &mut snaps);
    for (li, &i) in visited.iter().enumerate() {
        let sigma = cfg.sigmas[i];
        let alpha = eps * sigma * sigma / (sigma_l * sigma_l);
        let noise_scale = (2.0 * alpha).sqrt();
        let sigma_t = Tensor::full([batch], sigma, opts);
        for t in 0..cfg.langevin.steps_per_level {
            let z = noise.gaussian(&shape).to_kind(Kind::Float).to_device(device);
            if let Some((y, m, _)) = &known {
                x = (y + &z * sigma).where_self(m, &x);
            }
            let s = guided_score(score, &x, &sigma_t, sigma, known.as_ref(), &mut evaluations);
            let stepped = (&x + s * alpha) + z * noise_scale;
            x = match &known {
                Some((_, m, _)) => x.where_self(m, &stepped),
                None => stepped,
            };
            check_finite(&x, i, sigma, Some(t))?;
        }
        if let Some(s) = cfg.snapshots
            && snapshot_after(li, visited.len(), s.every)
        {
            snap(&x, &mut snaps);
        }
        progress(li + 1, visited.len());
    }
    if cfg.langevin.denoise {
        let sigma_t = Tensor::full([batch], sigma_l, opts);
        // Unguided, as traj-core: the guidance term would overshoot in this larger step.
        let s = score(&x, &sigma_t);
        evaluations += 1;
        let stepped = &x + s * (sigma_l * sigma_l);
        x = match &known {
            Some((_, m, _)) => x.where_self(m, &stepped),
            None => stepped,
        };
        check_finite(&x, last, sigma_l, None)?;
    }
    let mut x = x.clamp(0.0, 1.0);
    if let Some((y, m, _)) = &known {
        x = y.where_self(m, &x);
    }
    snap(&x, &mut snaps);
    let snapshots = cfg.snapshots.map(|_| Tensor::cat(&snaps, 0));
    Ok(Sampled {
        x,
        snapshots,
        evaluations,
    })
}

/// The score at `x` and `sigma`, with reconstruction guidance when `known` has a positive
/// weight (module docs); counts the evaluations.
fn guided_score(
    score: &mut dyn FnMut(&Tensor, &Tensor) -> Tensor,
    x: &Tensor,
    sigma_t: &Tensor,
    sigma: f64,
    known: Option<&(Tensor, Tensor, f32)>,
    evaluations: &mut usize,
) -> Tensor {
    let s = score(x, sigma_t);
    *evaluations += 1;
    let Some((y, m, w)) = known.filter(|k| k.2 > 0.0) else {
        return s;
    };
    *evaluations += 1;
    let s2 = (sigma * sigma) as f32;
    let r = (y - (x + &s * f64::from(s2))) * m.to_kind(Kind::Float);
    let r_max = r.abs().amax([1, 2, 3], true);
    let positive = r_max.gt(0.0);
    // d = 0.1 sigma / max|r| per sample (f32, as traj-core), 1 where r vanishes.
    let d =
        (r_max.ones_like() * f64::from(0.1 * sigma as f32)).divide(&r_max.where_self(&positive, &r_max.ones_like()));
    let shifted = x + &d * &r;
    let ss = score(&shifted, sigma_t);
    let pull = (r / f64::from(s2) + (ss - &s) / &d) * f64::from(*w);
    &s + pull.where_self(&positive, &s.zeros_like())
}

/// [`annealed_langevin`] with the NCSNv2 score network (nodes and device from the model's
/// inputs: `device` must be the VarStore's).
pub fn sample_ncsnv2(
    model: &Ncsnv2,
    batch: i64,
    device: Device,
    cfg: &SamplerConfig,
    noise: &mut dyn NoiseSource,
) -> Result<Sampled, SampleError> {
    let nodes = model.config().nodes;
    annealed_langevin(&mut |x, s| model.forward(x, s), batch, nodes, device, cfg, noise)
}

/// Unscales images `[B, 1, 6, n]` (any float kind, any device) into trajectories
/// `[B, 5, n]` (f64, physical units: t s, x y km, vx vy km/s); the sixth row is dropped.
pub fn unscale_images(x: &Tensor, scaling: &Scaling) -> Vec<f64> {
    let size = x.size();
    assert!(
        size.len() == 4 && size[1] == CHANNELS && size[2] == ROWS,
        "unscale_images: x must be [B, 1, 6, n], got {size:?}"
    );
    let (b, n) = (size[0] as usize, size[3] as usize);
    let flat = x.to_device(Device::Cpu).to_kind(Kind::Double).contiguous().view([-1]);
    let img: Vec<f64> = Vec::<f64>::try_from(&flat).expect("f64 tensor to Vec");
    let mut out = vec![0.0; b * 5 * n];
    for (src, dst) in img.chunks_exact(6 * n).zip(out.chunks_exact_mut(5 * n)) {
        scaling.unscale(src, dst);
    }
    out
}

/// Which generator [`generate`] uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseKind {
    /// [`TchNoise`], seeded once at the start of the run.
    Tch,
    /// [`PortableNoise`]: sample `j` of the run uses stream `j`, whatever the batch size.
    Portable,
}

/// Options of [`generate`].
#[derive(Clone, Copy, Debug)]
pub struct GenerateOptions {
    /// Number of samples.
    pub count: usize,
    /// Samples per batch (the last batch may be smaller).
    pub batch: usize,
    /// Seed of the noise.
    pub seed: u64,
    /// Generator.
    pub noise: NoiseKind,
    /// Where the score runs.
    pub device: Device,
}

/// Progress after each batch.
#[derive(Clone, Copy, Debug)]
pub struct BatchProgress {
    /// Samples finished.
    pub done: usize,
    /// Samples in all.
    pub count: usize,
    /// Seconds since the start.
    pub seconds: f64,
}

/// What [`generate`] produced.
#[derive(Clone, Debug)]
pub struct Generated {
    /// `[count, 5, nodes]` f64 in physical units.
    pub trajectories: Vec<f64>,
    /// `[S, 5, nodes]` f64 snapshots of the chosen sample, if requested.
    pub snapshots: Option<Vec<f64>>,
    /// Number of snapshots S (0 without).
    pub snapshot_count: usize,
    /// Nodes n.
    pub nodes: usize,
    /// Score evaluations per sample.
    pub evaluations: usize,
    /// Wall time of the sampling, s.
    pub seconds: f64,
}

/// Draws `opts.count` samples in batches of `opts.batch` and unscales them with `scaling`.
/// `cfg.snapshots.sample` indexes the whole run.
pub fn generate(
    score: &mut dyn FnMut(&Tensor, &Tensor) -> Tensor,
    nodes: i64,
    cfg: &SamplerConfig,
    scaling: &Scaling,
    opts: &GenerateOptions,
    progress: &mut dyn FnMut(BatchProgress),
) -> Result<Generated, SampleError> {
    if opts.count == 0 || opts.batch == 0 {
        return Err(SampleError::Config("count and batch must be at least 1".into()));
    }
    if let Some(s) = cfg.snapshots
        && s.sample >= opts.count
    {
        return Err(SampleError::Config(format!(
            "snapshot sample {} is outside the {} samples",
            s.sample, opts.count
        )));
    }
    let evaluations = cfg.evaluations()?;
    let snapshot_count = cfg.snapshot_count()?;
    let start = Instant::now();
    let mut tch_noise = match opts.noise {
        NoiseKind::Tch => Some(TchNoise::new(opts.seed, opts.device)),
        NoiseKind::Portable => None,
    };
    let mut trajectories = Vec::with_capacity(opts.count * 5 * nodes as usize);
    let mut snapshots = None;
    let mut first = 0usize;
    while first < opts.count {
        if crate::interrupt::requested() {
            return Err(SampleError::Interrupted);
        }
        let b = opts.batch.min(opts.count - first);
        let mut batch_cfg = cfg.clone();
        batch_cfg.snapshots = cfg
            .snapshots
            .filter(|s| (first..first + b).contains(&s.sample))
            .map(|s| SnapshotConfig {
                sample: s.sample - first,
                ..s
            });
        let mut portable;
        let noise: &mut dyn NoiseSource = match tch_noise.as_mut() {
            Some(t) => t,
            None => {
                portable = PortableNoise::new(opts.seed, first as u64, opts.device);
                &mut portable
            }
        };
        let out = annealed_langevin(score, b as i64, nodes, opts.device, &batch_cfg, noise)?;
        trajectories.extend(unscale_images(&out.x, scaling));
        if let Some(s) = &out.snapshots {
            snapshots = Some(unscale_images(s, scaling));
        }
        first += b;
        progress(BatchProgress {
            done: first,
            count: opts.count,
            seconds: start.elapsed().as_secs_f64(),
        });
    }
    Ok(Generated {
        trajectories,
        snapshots,
        snapshot_count,
        nodes: nodes as usize,
        evaluations,
        seconds: start.elapsed().as_secs_f64(),
    })
}
