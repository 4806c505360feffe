//! The bridge from a trained tch model to the writers of `traj-export`: the variables as
//! [`NamedTensor`]s, and the tch forward pass on plain slices to check an export against.

use tch::{Device, Kind, TchError, Tensor, nn};
use traj_core::weights::{Architecture, Header, Schedule};
use traj_export::NamedTensor;

use crate::model::Ncsnv2;
use crate::model::ncsnv2::ROWS;
use crate::train::{LoadedRun, sorted_variables};

/// Every variable of `vs` as a [`NamedTensor`] (its `state_dict` name, shape and f32 values,
/// copied to the host), sorted by name.
///
/// Errors: a [`TchError`] if libtorch cannot convert a variable to f32 on the CPU.
pub fn named_tensors(vs: &nn::VarStore) -> Result<Vec<NamedTensor>, TchError> {
    let (names, tensors) = sorted_variables(vs);
    names
        .into_iter()
        .zip(tensors)
        .map(|(name, t)| {
            // Sizes from libtorch are never negative.
            let shape = t.size().iter().map(|&d| d as usize).collect();
            let flat = t
                .f_to_device(Device::Cpu)?
                .f_to_kind(Kind::Float)?
                .f_contiguous()?
                .f_reshape([-1])?;
            Ok(NamedTensor {
                name,
                shape,
                data: Vec::<f32>::try_from(&flat)?,
            })
        })
        .collect()
}

/// The tch score `model.forward(x, sigma)` without gradients, on slices: `x` is `[batch, 1,
/// 6, nodes]` row-major (scaled image in [0, 1]), `sigma` is `[batch]`; returns `[batch, 1,
/// 6, nodes]` row-major. The model's variables must be on the CPU (where exports run).
///
/// Errors: [`TchError::Shape`] when `nodes` is not the model's column count or a slice has
/// the wrong length (checked here, because `Ncsnv2::forward` panics on a bad shape); other
/// [`TchError`]s from libtorch.
pub fn tch_forward_f32(
    model: &Ncsnv2,
    x: &[f32],
    sigma: &[f32],
    batch: usize,
    nodes: usize,
) -> Result<Vec<f32>, TchError> {
    let want_nodes = model.config().nodes;
    if nodes as i64 != want_nodes {
        return Err(TchError::Shape(format!(
            "the model has {want_nodes} columns, {nodes} asked for"
        )));
    }
    let rows = ROWS as usize;
    if batch == 0 || x.len() != batch * rows * nodes || sigma.len() != batch {
        return Err(TchError::Shape(format!(
            "x has {} values and sigma {}; batch {batch} x 1 x {rows} x {nodes} needs {} and {batch}",
            x.len(),
            sigma.len(),
            batch * rows * nodes
        )));
    }
    let b = batch as i64;
    let xt = Tensor::f_from_slice(x)?.f_view([b, 1, ROWS, want_nodes])?;
    let st = Tensor::f_from_slice(sigma)?;
    let out = tch::no_grad(|| model.forward(&xt, &st));
    Vec::<f32>::try_from(&out.f_contiguous()?.f_reshape([-1])?)
}

/// A run whose settings make no flat-file header.
#[derive(Debug)]
pub enum FlatHeaderError {
    /// A setting does not fit the header's 32-bit field.
    DoesNotFit {
        /// The setting.
        what: &'static str,
        /// Its value.
        value: String,
    },
    /// The header the settings make does not validate.
    Invalid(traj_core::weights::FormatError),
}

impl std::fmt::Display for FlatHeaderError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FlatHeaderError::DoesNotFit { what, value } => write!(f, "{what} {value} does not fit the header"),
            FlatHeaderError::Invalid(e) => write!(f, "the run's settings make no valid header: {e}"),
        }
    }
}

impl std::error::Error for FlatHeaderError {}

/// The flat-file header a run's weights carry: architecture, image size, the run's noise
/// schedule and Langevin settings, the dataset scaling and the checkpoint's step.
pub fn flat_header(run: &LoadedRun) -> Result<Header, FlatHeaderError> {
    let cfg = &run.config;
    fn field<T: Copy + std::fmt::Display>(v: T, what: &'static str) -> Result<u32, FlatHeaderError>
    where
        u32: TryFrom<T>,
    {
        u32::try_from(v).map_err(|_| FlatHeaderError::DoesNotFit {
            what,
            value: v.to_string(),
        })
    }
    let levels = field(cfg.schedule.levels, "noise levels")?;
    let steps_per_level = field(cfg.langevin.steps_per_level, "Langevin steps per level")?;
    let header = Header {
        family: run.family,
        architecture: Architecture::Ncsnv2,
        ngf: field(cfg.model.ngf, "ngf")?,
        channels: 1,
        rows: field(run.family.rows().len(), "rows")?,
        nodes: field(cfg.model.nodes, "nodes")?,
        schedule: Schedule {
            sigma_max: cfg.schedule.sigma_max,
            sigma_min: cfg.schedule.sigma_min,
            levels,
            steps_per_level,
            eps: cfg.langevin.eps,
            denoise: cfg.langevin.denoise,
        },
        scaling: run.scaling.to_core(),
        train_steps: run.step,
        window: run.window,
    };
    header.validate().map_err(FlatHeaderError::Invalid)?;
    Ok(header)
}
