//! `traj export`: a training run's EMA weights (`--run`, needs the `torch` feature) or a flat
//! weight file (`--weights`, also in the inference-only build) as a flat weight file (f16 or
//! f32) or an ONNX model, each reloaded and checked before it is written.
//!
//! - flat: reread through `traj-core`'s reader; every f32 value must be bit-identical to the
//!   source, every f16 value equal to its rounding (`traj_export::flat::verify`).
//! - onnx: run in tract-onnx on fresh random inputs (x uniform in [0, 1], one sigma per sample
//!   drawn log-uniformly over the schedule's range) against the source's forward pass (tch for
//!   a run, traj-core's network for a flat file); the largest relative error,
//!   max |onnx - reference| / max |reference| per batch, must be at most 1e-4.
//!
//! Nothing is written unless the check passes; the file is written atomically.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use serde_json::{Value, json};
use traj_core::nn::Ncsnv2;
use traj_core::weights::{Dtype, Header, WeightsView};
use traj_export::flat::AlignedBytes;
use traj_export::{NamedTensor, flat, onnx};

use super::{CheckError, CliError, Report};
use crate::dataset::SplitMix64;
#[cfg(feature = "torch")]
use crate::train::{LoadedRun, load_run};

/// The largest relative error an ONNX export may show against tch.
pub const ONNX_MAX_REL_ERROR: f64 = 1e-4;

/// Which file to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// The flat weight format that traj-core and the firmware read in place.
    Flat,
    /// ONNX (opset 17, f32 initializers) for onnxruntime, tract and Netron.
    Onnx,
}

/// Stored precision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DtypeArg {
    /// binary16, rounded once to nearest even (flat format only).
    F16,
    /// binary32, the training precision.
    F32,
}

/// Arguments of `traj export`.
#[derive(clap::Args, Debug)]
#[command(group = clap::ArgGroup::new("source").required(true).args(["run", "weights"]))]
pub struct Args {
    /// The training run folder (config.toml, checkpoint, scaling.json); its EMA weights are
    /// exported. Needs the `torch` feature (libtorch).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// A flat weight file to convert instead (to the other precision, or to ONNX), e.g. the
    /// shipped f32 file. No libtorch needed: the ONNX check compares with traj-core's network.
    /// From an f16 file the values are its f16 values, widened exactly.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Flat)]
    pub format: Format,
    /// Stored precision (ONNX: f32 only).
    #[arg(long, value_enum, default_value_t = DtypeArg::F16)]
    pub dtype: DtypeArg,
    /// Output file (conventionally .trajw for flat, .onnx for ONNX).
    #[arg(long)]
    pub out: PathBuf,
    /// Random inputs (batches of 4) on which an ONNX export is compared with tch.
    #[arg(long, default_value_t = 4)]
    pub check_batches: usize,
    /// Seed of those inputs.
    #[arg(long, default_value_t = 1)]
    pub check_seed: u64,
}

/// Where the exported weights come from: the header, the tensors, and the forward pass the
/// ONNX file is checked against.
struct Source {
    header: Header,
    /// The format version to write: a flat file's own (re-exporting a file keeps its bytes),
    /// the current one for a training run.
    version: traj_core::weights::Version,
    tensors: Vec<NamedTensor>,
    reference: Reference,
}

enum Reference {
    /// A training run's tch model.
    #[cfg(feature = "torch")]
    Tch(Box<LoadedRun>),
    /// traj-core's network on the flat file's bytes.
    Core(AlignedBytes),
}

impl Reference {
    fn name(&self) -> &'static str {
        match self {
            #[cfg(feature = "torch")]
            Reference::Tch(_) => "tch",
            Reference::Core(_) => "traj-core",
        }
    }
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    if let Some(dir) = args.out.parent() {
        super::check_out_folder(dir)?;
    }
    let source = match (&args.run, &args.weights) {
        (Some(run), None) => from_run(run)?,
        (None, Some(weights)) => from_flat(weights)?,
        _ => return Err(CliError::Usage("give one of --run and --weights".into())),
    };
    match args.format {
        Format::Flat => export_flat(args, &source),
        Format::Onnx => {
            if args.dtype != DtypeArg::F32 {
                return Err(CliError::Usage("ONNX exports are f32 only: pass --dtype f32".into()));
            }
            export_onnx(args, &source)
        }
    }
}

#[cfg(feature = "torch")]
fn from_run(run: &Path) -> Result<Source, CliError> {
    let loaded = load_run(run, tch::Device::Cpu).map_err(|source| CliError::Train { run: None, source })?;
    let tensors = crate::export::named_tensors(&loaded.vs).map_err(|source| CliError::Tch {
        what: Some("reading the weights"),
        source,
    })?;
    let header = header_for(&loaded)?;
    Ok(Source {
        header,
        version: traj_core::weights::version_for(&header),
        tensors,
        reference: Reference::Tch(Box::new(loaded)),
    })
}

#[cfg(not(feature = "torch"))]
fn from_run(_: &Path) -> Result<Source, CliError> {
    Err(CliError::Usage(
        "--run needs libtorch, which this traj was built without (the `torch` feature); export from a flat file with --weights".into(),
    ))
}

/// The header and every tensor (as f32) of the flat file at `path`.
fn from_flat(path: &Path) -> Result<Source, CliError> {
    let raw = std::fs::read(path).map_err(|source| CliError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bytes = AlignedBytes::copy_from(&raw);
    let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|source| CliError::Weights {
        file: path.display().to_string(),
        source,
    })?;
    let mut tensors = Vec::new();
    for (name, t) in view.tensors() {
        let mut data = vec![0.0f32; t.len()];
        t.widen_into(&mut data).map_err(|source| CliError::Tensor {
            name: name.to_owned(),
            source,
        })?;
        let shape = t.shape.dims().iter().map(|&d| d as usize).collect();
        tensors.push(NamedTensor {
            name: name.to_owned(),
            shape,
            data,
        });
    }
    let header = *view.header();
    let version = view.version().min_known();
    Ok(Source {
        header,
        version,
        tensors,
        reference: Reference::Core(bytes),
    })
}

/// [`crate::export::flat_header`] as a CLI error.
#[cfg(feature = "torch")]
pub fn header_for(run: &LoadedRun) -> Result<Header, CliError> {
    crate::export::flat_header(run).map_err(CliError::FlatHeader)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    crate::interrupt::check()?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| CliError::Io {
            path: dir.to_path_buf(),
            source: e,
        })?;
    }
    crate::atomic::write_atomic(path, bytes).map_err(|e| CliError::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

fn export_flat(args: &Args, source: &Source) -> Result<Report, CliError> {
    let (header, tensors) = (source.header, source.tensors.as_slice());
    let dtype = match args.dtype {
        DtypeArg::F16 => Dtype::F16,
        DtypeArg::F32 => Dtype::F32,
    };
    let bytes = flat::write_as(source.version, &header, tensors, dtype).map_err(|source| CliError::Flat {
        what: "flat export",
        source,
    })?;
    let check = flat::verify(&bytes, tensors).map_err(|source| CliError::Flat {
        what: "flat export failed its reload check",
        source,
    })?;
    write_file(&args.out, &bytes)?;
    let dtype_name = if dtype == Dtype::F16 { "f16" } else { "f32" };
    let json = json!({
        "format": "flat", "dtype": dtype_name, "out": args.out, "bytes": check.bytes,
        "crc32": format!("{:08x}", check.crc32), "ngf": header.ngf, "nodes": header.nodes,
        "train_steps": header.train_steps, "tensors": check.tensors, "values": check.values,
        "source": source.reference.name(),
        "check": {
            "reader": "traj-core WeightsView", "bit_exact_values": check.exact,
            "max_abs_error": check.max_abs_error, "max_rel_error": check.max_rel_error,
        },
    });
    let text = format!(
        "wrote {} ({} flat, {} bytes, CRC-32 {:08x}): ngf {}, {} nodes, step {}\n  reloaded through traj-core: {} tensors, {} values, {} bit-identical to the source ({}){}",
        args.out.display(),
        dtype_name,
        check.bytes,
        check.crc32,
        header.ngf,
        header.nodes,
        header.train_steps,
        check.tensors,
        check.values,
        check.exact,
        source.reference.name(),
        if dtype == Dtype::F16 {
            format!(
                ", every value equal to its f16 rounding (max relative change {:.2e})",
                check.max_rel_error
            )
        } else {
            String::new()
        },
    );
    Ok(Report { json, text })
}

/// The forward pass of `reference` on `batch` images `x` (`[batch, 6, nodes]`) at `sigma`.
fn reference_forward(
    reference: &Reference,
    x: &[f32],
    sigma: &[f32],
    batch: usize,
    nodes: usize,
) -> Result<Vec<f32>, CliError> {
    match reference {
        #[cfg(feature = "torch")]
        Reference::Tch(loaded) => {
            crate::export::tch_forward_f32(&loaded.model, x, sigma, batch, nodes).map_err(|source| CliError::Tch {
                what: Some("tch forward"),
                source,
            })
        }
        Reference::Core(bytes) => {
            let forward = |e: traj_core::Error| CliError::Network {
                what: "traj-core forward",
                source: e,
            };
            let view = WeightsView::from_bytes(bytes.as_slice()).map_err(|e| forward(e.into()))?;
            let net = Ncsnv2::new(&view).map_err(|e| forward(e.into()))?;
            let mut scratch = vec![0.0f32; Ncsnv2::scratch_len(net.ngf(), nodes)];
            let len = 6 * nodes;
            let mut out = vec![0.0f32; batch * len];
            for ((x, out), &s) in x.chunks_exact(len).zip(out.chunks_exact_mut(len)).zip(sigma) {
                net.forward(x, s, &mut scratch, out).map_err(|e| forward(e.into()))?;
            }
            Ok(out)
        }
    }
}

/// Compares an ONNX model with the source's forward pass on `batches` random batches of 4;
/// returns the largest relative error per batch, max |onnx - reference| / max |reference|,
/// and the largest elementwise absolute error.
fn check_onnx(source: &Source, model_bytes: &[u8], batches: usize, seed: u64) -> Result<(f64, f64), CliError> {
    const BATCH: usize = 4;
    let nodes = source.header.nodes as usize;
    let tract =
        onnx::TractModel::load(model_bytes, BATCH, nodes).map_err(|source| CliError::Onnx { what: "tract", source })?;
    let schedule = &source.header.schedule;
    let (lo, hi) = (schedule.sigma_min.ln(), schedule.sigma_max.ln());
    let mut rng = SplitMix64::new(seed);
    let mut uniform = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let (mut worst_rel, mut worst_abs) = (0.0f64, 0.0f64);
    for _ in 0..batches {
        let x: Vec<f32> = (0..BATCH * 6 * nodes).map(|_| uniform() as f32).collect();
        let sigma: Vec<f32> = (0..BATCH).map(|_| (lo + (hi - lo) * uniform()).exp() as f32).collect();
        let want = reference_forward(&source.reference, &x, &sigma, BATCH, nodes)?;
        let got = tract
            .run(&x, &sigma)
            .map_err(|source| CliError::Onnx { what: "tract", source })?;
        let scale = want.iter().fold(0.0f64, |m, v| m.max(f64::from(v.abs())));
        let diff = want
            .iter()
            .zip(&got)
            .fold(0.0f64, |m, (a, b)| m.max(f64::from((a - b).abs())));
        if !(diff.is_finite() && scale > 0.0) {
            return Err(CliError::Check(CheckError::OnnxOutput));
        }
        worst_rel = worst_rel.max(diff / scale);
        worst_abs = worst_abs.max(diff);
    }
    Ok((worst_rel, worst_abs))
}

fn export_onnx(args: &Args, source: &Source) -> Result<Report, CliError> {
    if args.check_batches == 0 {
        return Err(CliError::Usage(
            "--check-batches must be at least 1: every export is checked".into(),
        ));
    }
    let h = &source.header;
    let cfg = onnx::OnnxConfig::new(h.ngf as usize, h.nodes as usize);
    let onnx_export = |e| CliError::Onnx {
        what: "ONNX export",
        source: e,
    };
    let model = onnx::ncsnv2_model(cfg, &source.tensors).map_err(onnx_export)?;
    let bytes = onnx::write(&model).map_err(onnx_export)?;
    let (rel, abs) = check_onnx(source, &bytes, args.check_batches, args.check_seed)?;
    let reference = source.reference.name();
    if rel > ONNX_MAX_REL_ERROR {
        return Err(CliError::Check(CheckError::OnnxDiffers {
            reference,
            rel,
            limit: ONNX_MAX_REL_ERROR,
        }));
    }
    write_file(&args.out, &bytes)?;
    let json: Value = json!({
        "format": "onnx", "dtype": "f32", "out": args.out, "bytes": bytes.len(), "opset": cfg.opset,
        "ngf": h.ngf, "nodes": h.nodes, "train_steps": h.train_steps, "source": reference,
        "check": {
            "runtime": "tract-onnx", "reference": reference, "batches": args.check_batches, "batch": 4,
            "max_rel_error": rel, "max_abs_error": abs, "limit": ONNX_MAX_REL_ERROR,
        },
    });
    let text = format!(
        "wrote {} (ONNX opset {}, {} bytes): ngf {}, {} nodes, step {}\n  tract-onnx vs {reference} on {} random batches of 4: max relative error {rel:.2e} (limit {ONNX_MAX_REL_ERROR:e})",
        args.out.display(),
        cfg.opset,
        bytes.len(),
        h.ngf,
        h.nodes,
        h.train_steps,
        args.check_batches,
    );
    Ok(Report { json, text })
}
