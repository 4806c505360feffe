//! The `traj` command line: argument parsing and one module per subcommand.
//!
//! Every subcommand returns a [`Report`]: a JSON object (printed alone on stdout with
//! `--json`) and the same facts as text for people. Errors are [`CliError`]s, printed on
//! stderr by `main` with exit status 2.

#[cfg(feature = "torch")]
mod curve;
mod dataset;
mod drn;
mod ephem;
mod error;
mod evaluate;
mod export;
mod generate;
mod info;
mod lambert;
mod low_thrust;
mod porkchop;
mod refine;
mod sample;
#[cfg(feature = "torch")]
mod train;
#[cfg(feature = "torch")]
mod train_and_export;

use std::path::Path;

use clap::{Parser, Subcommand};
pub use error::{CheckError, CliError};

/// What a subcommand produced.
pub struct Report {
    /// Machine-readable result (one JSON object).
    pub json: serde_json::Value,
    /// The same result for people.
    pub text: String,
}

/// Initial guesses for ballistic Earth->Mars transfers: astrodynamics, the paper's dataset,
/// and (with later releases) diffusion-model training, sampling and evaluation.
///
/// Units on the command line are SI unless a flag's name says otherwise (`--r1-m`,
/// `--tof-s`, `--tof-days`). Every subcommand accepts `--json` and then prints exactly one
/// JSON object on stdout; errors go to stderr with exit status 2.
#[derive(Parser, Debug)]
#[command(name = "traj", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// Print one JSON object on stdout instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Position and velocity of Earth (EM barycentre) or Mars, heliocentric ecliptic J2000.
    #[command(allow_negative_numbers = true)]
    Ephem(ephem::Args),
    /// Solve a planar Lambert problem (orbit normal +z, or -z with --retrograde).
    #[command(allow_negative_numbers = true)]
    Lambert(lambert::Args),
    /// Departure C3 and arrival v-infinity of the direct Earth->Mars Lambert arc over a grid
    /// of departure dates and times of flight: porkchop maps (PNG) and a CSV.
    Porkchop(porkchop::Args),
    /// Generate the paper's dataset of 26,019 Earth->Mars transfers at N nodes.
    Dataset(dataset::Args),
    /// DRN, EDRN, Lambert dv and endpoint misses of trajectories in a .npy file.
    #[command(allow_negative_numbers = true)]
    Drn(drn::Args),
    /// Judge generated transfers: DRN, EDRN, Lambert dv, endpoint misses, grid coverage,
    /// distance to the held-out set, defect per segment; evaluation.json and figures.
    Evaluate(evaluate::Args),
    /// Annealed Langevin samples of the shipped model (or of a flat weight file or a training
    /// run's EMA weights), unscaled to the dataset's units: float64 [N, 5, n] .npy (and
    /// denoising snapshots of one sample).
    Sample(sample::Args),
    /// Guesses for a chosen departure date and time of flight (inpainting with the shipped
    /// model: by default 20 few-step evaluations from the polar guess, the end shift holding
    /// Earth and Mars), checked against those boundary conditions; `--refine` converges them.
    #[command(allow_negative_numbers = true)]
    Generate(generate::Args),
    /// Refine guesses into converged transfers (traj-core's multiple-shooting corrector),
    /// against baseline guesses for the same boundary conditions; table, refined .npy, figure.
    #[command(allow_negative_numbers = true)]
    Refine(refine::Args),
    /// Export a training run's EMA weights (or convert a flat weight file): the flat format
    /// (f16 or f32) that traj-core and the firmware read in place, or ONNX; each file is
    /// reloaded and checked before writing.
    Export(export::Args),
    #[cfg(feature = "torch")]
    /// Train the NCSNv2 score model (TOML config, command-line overrides, checkpoints,
    /// `--resume RUN_DIR`).
    Train(train::Args),
    #[cfg(feature = "torch")]
    /// Sample quality against training steps: the run's kept checkpoints (`--keep-every`),
    /// each sampled and evaluated alike; table, curve.json, curve.csv, drn-vs-steps.png.
    Curve(curve::Args),
    #[cfg(feature = "torch")]
    /// The main job: dataset, a recipe's training stages (each resumable), sampling,
    /// evaluation, export (flat f16 and f32, ONNX). The default trains model size 1 in one run
    /// from fresh weights; `--preset shipped` runs the shipped model's six-stage chain;
    /// `--preset smoke` runs the whole pipeline on a tiny model in under a minute.
    TrainAndExport(train_and_export::Args),
    /// Low-thrust transfers by the indirect method (Pontryagin, shooting on the costates):
    /// `solve` one rendezvous from a problem file, build the Earth->Mars `dataset`,
    /// `generate` guesses with the low-thrust model, `benchmark` guesses against random
    /// restarts.
    #[command(subcommand)]
    LowThrust(low_thrust::LowThrustCommand),
    /// Build and runtime facts: versions, libtorch, CUDA.
    Info(info::Args),
}

/// Runs a parsed command line. A failure while Ctrl-C is pending is reported as
/// [`CliError::Interrupted`]: the loops that stop on Ctrl-C end with whatever error their
/// callers make of it.
pub fn run(cli: &Cli) -> Result<Report, CliError> {
    match run_command(cli) {
        Err(e) if crate::interrupt::requested() && !matches!(e, CliError::Interrupted(_)) => {
            Err(crate::interrupt::Interrupted.into())
        }
        other => other,
    }
}

fn run_command(cli: &Cli) -> Result<Report, CliError> {
    match &cli.command {
        Command::Ephem(a) => ephem::run(a),
        Command::Lambert(a) => lambert::run(a),
        Command::Porkchop(a) => porkchop::run(a),
        Command::Dataset(a) => dataset::run(a, cli.json),
        Command::Drn(a) => drn::run(a),
        Command::Evaluate(a) => evaluate::run(a),
        Command::Sample(a) => sample::run(a),
        Command::Generate(a) => generate::run(a),
        Command::Refine(a) => refine::run(a),
        Command::Export(a) => export::run(a),
        #[cfg(feature = "torch")]
        Command::Train(a) => train::run(a, cli.json),
        #[cfg(feature = "torch")]
        Command::Curve(a) => curve::run(a),
        #[cfg(feature = "torch")]
        Command::TrainAndExport(a) => train_and_export::run(a),
        Command::LowThrust(c) => low_thrust::run(c),
        Command::Info(a) => info::run(a),
    }
}

/// The bytes of the weight file `given`, or without one the shipped model's f32 weights built
/// into the binary (`shipped`: `(traj_models::f32_bytes(), traj_models::F32_REPO_PATH)` or
/// the low-thrust model's), with the name reports give the file: its path as given, or the
/// shipped file's path in the repository. The built-in copy makes an installed `traj` work
/// with the checkout gone.
pub(crate) fn read_weights(
    given: Option<&Path>,
    shipped: (&'static [u8], &'static str),
) -> Result<(traj_export::flat::AlignedBytes, String), CliError> {
    match given {
        Some(path) => {
            let raw = std::fs::read(path).map_err(|source| CliError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            Ok((
                traj_export::flat::AlignedBytes::copy_from(&raw),
                path.display().to_string(),
            ))
        }
        None => Ok((
            traj_export::flat::AlignedBytes::copy_from(shipped.0),
            shipped.1.to_string(),
        )),
    }
}

/// Runs one subcommand from its argument list and returns its JSON report; its progress
/// still goes to stderr (the stage runs as without `--json`).
#[cfg(feature = "torch")]
pub(crate) fn stage(args: &[String]) -> Result<serde_json::Value, CliError> {
    let argv = std::iter::once("traj".to_string()).chain(args.iter().cloned());
    let cli = Cli::try_parse_from(argv).map_err(|e| CliError::Usage(format!("internal stage {args:?}: {e}")))?;
    run(&cli).map(|r| r.json)
}

/// A path as a [`stage`] argument.
#[cfg(feature = "torch")]
pub(crate) fn path_arg(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// Reads a trajectories file (`traj sample`'s and `traj generate`'s output, the dataset's
/// `trajectories.npy`): float `[B, 5, n]` with `B >= 1`, `n >= 2`, rows t (s), x, y (km), vx,
/// vy (km/s), every value finite unless `allow_nonfinite`. traj's samplers never write NaN or
/// infinity (they stop with an error instead), so by default one is taken for a damaged or
/// foreign file and refused; `--allow-nonfinite` lets the caller count such trajectories as
/// failures instead. Returns `(data, B, n)`.
pub(crate) fn read_trajectories(
    path: &Path,
    flag: &str,
    allow_nonfinite: bool,
) -> Result<(Vec<f64>, usize, usize), CliError> {
    let arr = crate::npy::read_f64(path).map_err(|source| CliError::Npy {
        path: path.to_path_buf(),
        source,
    })?;
    let (b, n) = match arr.shape.as_slice() {
        [b, 5, n] if *n >= 2 && *b >= 1 => (*b, *n),
        other => {
            return Err(CliError::Usage(format!(
                "{flag} {}: expected shape [B, 5, n] with B >= 1 and n >= 2, got {other:?}",
                path.display()
            )));
        }
    };
    if let Some(i) = arr
        .data
        .iter()
        .position(|v| !v.is_finite())
        .filter(|_| !allow_nonfinite)
    {
        const ROWS: [&str; 5] = ["t", "x", "y", "vx", "vy"];
        let (j, row, node) = (i / (5 * n), i / n % 5, i % n);
        return Err(CliError::Usage(format!(
            "{flag} {}: trajectory {j} has the value {} in row {} at node {node}; traj never writes NaN or infinity, so the file is damaged or not a trajectories file (--allow-nonfinite counts such trajectories as failures)",
            path.display(),
            arr.data[i],
            ROWS[row]
        )));
    }
    Ok((arr.data, b, n))
}

/// Fails before any work when the output file `path` could not be written at the end: its
/// folder must exist and be a folder ([`crate::atomic`] creates no folders for files).
pub(crate) fn check_out_file(path: &Path) -> Result<(), CliError> {
    crate::atomic::check_target(path).map_err(|source| CliError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Fails before any work when the output folder `dir` could not be created at the end: its
/// nearest existing ancestor must be a folder.
pub(crate) fn check_out_folder(dir: &Path) -> Result<(), CliError> {
    let mut at = Some(dir);
    while let Some(p) = at.filter(|p| !p.as_os_str().is_empty()) {
        match std::fs::metadata(p) {
            Ok(m) if m.is_dir() => return Ok(()),
            Ok(_) => {
                return Err(CliError::Io {
                    path: dir.to_path_buf(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotADirectory,
                        format!("cannot create this folder: {} is a file", p.display()),
                    ),
                });
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                at = p.parent()
            }
            Err(source) => {
                return Err(CliError::Io {
                    path: p.to_path_buf(),
                    source,
                });
            }
        }
    }
    Ok(())
}

/// Parses `X,Y` into two finite numbers.
pub(crate) fn parse_pair(text: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y] = parts.as_slice() else {
        return Err(format!("expected two comma-separated numbers X,Y, got {text:?}"));
    };
    let num = |s: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("not a finite number: {s:?}"))
    };
    Ok([num(x)?, num(y)?])
}

/// Parses a finite number.
pub(crate) fn parse_finite(text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| format!("not a finite number: {text:?}"))
}
