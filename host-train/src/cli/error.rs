//! Why a subcommand failed: [`CliError`], one variant per cause, each keeping the library
//! error it came from.
//!
//! `main` prints an error as one line (`error: ` and its [`Display`](fmt::Display)) and exits
//! with status 2, whatever the variant. The variants are typed, not strings, so that a caller
//! of [`crate::cli::run`] can tell the causes apart and reach the library error through
//! [`std::error::Error::source`]; the message repeats the source's own text because it is the
//! only line people see.

use std::fmt;
use std::path::PathBuf;

/// Why a subcommand failed.
#[derive(Debug)]
pub enum CliError {
    /// The arguments are wrong (the message says how).
    Usage(String),
    /// A file could not be read or written.
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A .npy file is malformed or of the wrong shape.
    Npy {
        /// The file.
        path: PathBuf,
        /// Why.
        source: crate::npy::NpyError,
    },
    /// Dataset generation failed.
    Dataset(crate::dataset::DatasetError),
    /// A report could not be written as JSON.
    Json(serde_json::Error),
    /// The Lambert problem of the arguments has no solution, or its iteration did not converge.
    Lambert(traj_core::lambert::LambertError),
    /// A weight file did not pass traj-core's reader checks (magic, version, CRC-32, shapes).
    Weights {
        /// The file as the message names it: its path, or for a training run's weights
        /// converted in memory, the run's folder and `(EMA, f32)`.
        file: String,
        /// Why the reader refused it.
        source: traj_core::weights::FormatError,
    },
    /// A weight file holds a model of another problem family than the command needs.
    Family {
        /// The file as the message names it.
        file: String,
        /// The two families.
        source: traj_core::family::WrongFamily,
    },
    /// A tensor of a weight file could not be widened to f32.
    Tensor {
        /// The tensor's name.
        name: String,
        /// Why.
        source: traj_core::weights::LengthError,
    },
    /// A flat weight file could not be written, or failed its reload check.
    Flat {
        /// What was being done (the message's first words).
        what: &'static str,
        /// Why.
        source: traj_export::flat::FlatError,
    },
    /// An ONNX model could not be built, or tract could not load or run it.
    Onnx {
        /// What was being done (the message's first words).
        what: &'static str,
        /// Why.
        source: traj_export::onnx::OnnxError,
    },
    /// traj-core's network could not be set up from a weight file or evaluated.
    Network {
        /// What was being done (the message's first words).
        what: &'static str,
        /// Why: [`traj_core::Error::Weights`] or [`traj_core::Error::Network`].
        source: traj_core::Error,
    },
    /// A trajectory could not be measured (its shape, or its DRN).
    Metric {
        /// Which transfer of the dataset, when the message names it.
        transfer: Option<usize>,
        /// Why.
        source: traj_core::metrics::MetricError,
    },
    /// traj-core's sampler (`--engine core` or `batch`) refused or failed.
    Sampling(crate::sample::core_engine::EngineError),
    /// The libtorch sampler (`--engine tch`) failed.
    #[cfg(feature = "torch")]
    TchSampling(crate::sample::SampleError),
    /// traj-core's annealed Langevin sampler failed (a value became NaN or infinite).
    Langevin(traj_core::langevin::SampleError),
    /// Guesses for a boundary condition could not be made or checked.
    Generate {
        /// Which guess, when the message names it.
        guess: Option<usize>,
        /// Why.
        source: crate::generate::GenerateError,
    },
    /// A low-thrust trajectory could not be propagated.
    LowThrust {
        /// What was being done (the message's first words).
        what: &'static str,
        /// Why.
        source: traj_core::lowthrust::dop853::PropagationError,
    },
    /// A figure could not be made.
    Figure(crate::figures::FigureError),
    /// Training failed, or a training run could not be loaded.
    #[cfg(feature = "torch")]
    Train {
        /// The run's folder, when the message names it first.
        run: Option<PathBuf>,
        /// Why.
        source: crate::train::TrainError,
    },
    /// libtorch refused an operation on a model's tensors.
    #[cfg(feature = "torch")]
    Tch {
        /// What was being done (the message's first words), when the message says it.
        what: Option<&'static str>,
        /// Why.
        source: tch::TchError,
    },
    /// A training run's settings make no flat-file header.
    #[cfg(feature = "torch")]
    FlatHeader(crate::export::FlatHeaderError),
    /// A result that traj checks before writing it did not pass; nothing was written.
    Check(CheckError),
    /// Ctrl-C stopped the command ([`crate::interrupt`]); the message says what was kept.
    Interrupted(String),
}

/// A check that traj makes on its own results failed.
#[derive(Clone, Debug, PartialEq)]
pub enum CheckError {
    /// The generated dataset's largest DRN (exact Kepler) is above the limit: its arcs are
    /// exact, so only rounding may show.
    DatasetDrn {
        /// The largest DRN over the dataset.
        max_drn: f64,
        /// The largest allowed.
        limit: f64,
    },
    /// The ONNX model's output on a check batch is non-finite, or the reference's is all zero.
    OnnxOutput,
    /// The ONNX model, run in tract, differs from the source's forward pass by more than the
    /// limit.
    OnnxDiffers {
        /// The forward pass compared with (`tch` or `traj-core`).
        reference: &'static str,
        /// The largest relative error, max |onnx - reference| / max |reference| per batch.
        rel: f64,
        /// The largest allowed.
        limit: f64,
    },
    /// A training stage ran, but its run did not reach the stage's last step.
    StageStep {
        /// The stage's name.
        stage: String,
        /// The run's folder.
        dir: PathBuf,
        /// The step the stage ends at.
        step: u64,
    },
    /// An evaluation's summary has no mean of a quantity (no sample could be measured).
    NoMean {
        /// The quantity (`drn`, `dv1_scaled`, `dv2_scaled`).
        field: &'static str,
    },
}

impl fmt::Display for CheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CheckError::DatasetDrn { max_drn, limit } => {
                write!(f, "dataset check failed: max DRN {max_drn:e} > {limit:e}")
            }
            CheckError::OnnxOutput => write!(f, "ONNX check: non-finite or all-zero output"),
            CheckError::OnnxDiffers { reference, rel, limit } => write!(
                f,
                "ONNX export failed its check: tract differs from {reference} by {rel:.3e} (relative), more than {limit:e}; nothing written"
            ),
            CheckError::StageStep { stage, dir, step } => write!(
                f,
                "stage {stage}: the run in {} did not reach step {step}",
                dir.display()
            ),
            CheckError::NoMean { field } => {
                write!(f, "the evaluation has no mean {field} (every sample failed?)")
            }
        }
    }
}

impl std::error::Error for CheckError {}

impl From<crate::interrupt::Interrupted> for CliError {
    fn from(_: crate::interrupt::Interrupted) -> Self {
        CliError::Interrupted("stopped before writing its outputs; nothing was changed".into())
    }
}

impl From<crate::figures::FigureError> for CliError {
    fn from(e: crate::figures::FigureError) -> Self {
        CliError::Figure(e)
    }
}

impl From<crate::evaluate::reference::ReferenceError> for CliError {
    fn from(e: crate::evaluate::reference::ReferenceError) -> Self {
        use crate::evaluate::reference::ReferenceError;
        match e {
            ReferenceError::Io { path, source } => CliError::Io { path, source },
            ReferenceError::Npy { path, source } => CliError::Npy { path, source },
            e @ ReferenceError::NotADataset { .. } => CliError::Usage(e.to_string()),
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Usage(m) => write!(f, "{m}"),
            CliError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            // The reader's I/O errors already name the file.
            CliError::Npy {
                source: source @ crate::npy::NpyError::Io(_),
                ..
            } => write!(f, "{source}"),
            CliError::Npy { path, source } => write!(f, "{}: {source}", path.display()),
            CliError::Dataset(e) => write!(f, "{e}"),
            CliError::Json(e) => write!(f, "{e}"),
            CliError::Lambert(e) => write!(f, "{e}"),
            CliError::Weights { file, source } => write!(f, "{file}: not a valid weight file: {source}"),
            CliError::Family { file, source } => write!(f, "{file}: {source}"),
            CliError::Tensor { name, source } => write!(f, "{name}: {source}"),
            CliError::Flat { what, source } => write!(f, "{what}: {source}"),
            CliError::Onnx { what, source } => write!(f, "{what}: {source}"),
            // The module's own message: the facade's would add a second prefix after `what`.
            CliError::Network {
                what,
                source: traj_core::Error::Weights(e),
            } => write!(f, "{what}: {e}"),
            CliError::Network {
                what,
                source: traj_core::Error::Network(e),
            } => write!(f, "{what}: {e}"),
            CliError::Network { what, source } => write!(f, "{what}: {source}"),
            CliError::Metric {
                transfer: Some(i),
                source,
            } => write!(f, "transfer {i}: {source}"),
            CliError::Metric { transfer: None, source } => write!(f, "{source}"),
            CliError::Sampling(e) => write!(f, "{e}"),
            #[cfg(feature = "torch")]
            CliError::TchSampling(e) => write!(f, "{e}"),
            CliError::Langevin(e) => write!(f, "{e}"),
            CliError::Generate { guess: Some(j), source } => write!(f, "guess {j}: {source}"),
            CliError::Generate { guess: None, source } => write!(f, "{source}"),
            CliError::LowThrust { what, source } => write!(f, "{what}: {source}"),
            CliError::Figure(e) => write!(f, "{e}"),
            #[cfg(feature = "torch")]
            CliError::Train { run: Some(dir), source } => write!(f, "{}: {source}", dir.display()),
            #[cfg(feature = "torch")]
            CliError::Train { run: None, source } => write!(f, "{source}"),
            #[cfg(feature = "torch")]
            CliError::Tch { what: Some(w), source } => write!(f, "{w}: {source}"),
            #[cfg(feature = "torch")]
            CliError::Tch { what: None, source } => write!(f, "{source}"),
            #[cfg(feature = "torch")]
            CliError::FlatHeader(e) => write!(f, "{e}"),
            CliError::Check(e) => write!(f, "{e}"),
            CliError::Interrupted(m) => write!(f, "{}: {m}", crate::interrupt::Interrupted),
        }
    }
}

impl std::error::Error for CliError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            CliError::Usage(_) | CliError::Interrupted(_) => None,
            CliError::Io { source, .. } => Some(source),
            CliError::Npy { source, .. } => Some(source),
            CliError::Dataset(e) => Some(e),
            CliError::Json(e) => Some(e),
            CliError::Lambert(e) => Some(e),
            CliError::Weights { source, .. } => Some(source),
            CliError::Family { source, .. } => Some(source),
            CliError::Tensor { source, .. } => Some(source),
            CliError::Flat { source, .. } => Some(source),
            CliError::Onnx { source, .. } => Some(source),
            CliError::Network { source, .. } => Some(source),
            CliError::Metric { source, .. } => Some(source),
            CliError::Sampling(e) => Some(e),
            #[cfg(feature = "torch")]
            CliError::TchSampling(e) => Some(e),
            CliError::Langevin(e) => Some(e),
            CliError::Generate { source, .. } => Some(source),
            CliError::LowThrust { source, .. } => Some(source),
            CliError::Figure(e) => Some(e),
            #[cfg(feature = "torch")]
            CliError::Train { source, .. } => Some(source),
            #[cfg(feature = "torch")]
            CliError::Tch { source, .. } => Some(source),
            #[cfg(feature = "torch")]
            CliError::FlatHeader(e) => Some(e),
            CliError::Check(e) => Some(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use traj_core::lambert::LambertError;
    use traj_core::lowthrust::dop853::PropagationError;
    use traj_core::nn::NnError;
    use traj_core::weights::FormatError;
    use traj_export::flat::FlatError;

    use super::*;

    /// The error's source, downcast to `T`.
    fn source_as<T: std::error::Error + 'static>(e: &CliError) -> &T {
        let source = e.source().unwrap_or_else(|| panic!("{e:?} has no source"));
        source
            .downcast_ref::<T>()
            .unwrap_or_else(|| panic!("{e:?}: the source is not a {}", std::any::type_name::<T>()))
    }

    #[test]
    fn weights_keeps_the_readers_error() {
        let e = CliError::Weights {
            file: "w.trajw".into(),
            source: FormatError::BadMagic,
        };
        assert_eq!(
            e.to_string(),
            format!("w.trajw: not a valid weight file: {}", FormatError::BadMagic)
        );
        assert_eq!(source_as::<FormatError>(&e), &FormatError::BadMagic);
    }

    #[test]
    fn flat_and_low_thrust_put_what_first() {
        let e = CliError::Flat {
            what: "flat export",
            source: FlatError::TooLarge { bytes: 5 },
        };
        assert_eq!(e.to_string(), "flat export: flat: file would be 5 bytes (> 4 GiB)");
        assert_eq!(source_as::<FlatError>(&e), &FlatError::TooLarge { bytes: 5 });

        let e = CliError::LowThrust {
            what: "sampling the converged transfer",
            source: PropagationError::StepLimit,
        };
        assert_eq!(
            e.to_string(),
            "sampling the converged transfer: the integrator reached its step limit"
        );
        assert_eq!(source_as::<PropagationError>(&e), &PropagationError::StepLimit);
    }

    #[test]
    fn network_shows_the_modules_message_and_keeps_the_facade_error() {
        let nn = NnError::BadSigma;
        let e = CliError::Network {
            what: "traj-core forward",
            source: nn.into(),
        };
        assert_eq!(e.to_string(), format!("traj-core forward: {nn}"));
        assert_eq!(source_as::<traj_core::Error>(&e), &traj_core::Error::Network(nn));
    }

    #[test]
    fn metric_and_generate_name_the_transfer_or_guess_only_when_given() {
        let source = traj_core::metrics::MetricError::NonFinite;
        let e = CliError::Metric {
            transfer: Some(3),
            source,
        };
        assert_eq!(e.to_string(), format!("transfer 3: {source}"));
        assert_eq!(source_as::<traj_core::metrics::MetricError>(&e), &source);
        let e = CliError::Metric { transfer: None, source };
        assert_eq!(e.to_string(), source.to_string());

        let e = CliError::Generate {
            guess: Some(2),
            source: crate::generate::GenerateError::NoGuesses,
        };
        assert_eq!(e.to_string(), "guess 2: at least one guess is needed");
        assert!(matches!(
            source_as::<crate::generate::GenerateError>(&e),
            crate::generate::GenerateError::NoGuesses
        ));
    }

    #[test]
    fn checks_print_their_limits() {
        let e = CliError::Check(CheckError::DatasetDrn {
            max_drn: 2.5e-12,
            limit: 1e-12,
        });
        assert_eq!(e.to_string(), "dataset check failed: max DRN 2.5e-12 > 1e-12");
        assert!(matches!(source_as::<CheckError>(&e), CheckError::DatasetDrn { .. }));

        let e = CliError::Check(CheckError::OnnxDiffers {
            reference: "traj-core",
            rel: 2.0e-3,
            limit: 1e-4,
        });
        assert_eq!(
            e.to_string(),
            "ONNX export failed its check: tract differs from traj-core by 2.000e-3 (relative), more than 1e-4; nothing written"
        );
    }

    #[test]
    fn usage_and_interrupted_have_no_source() {
        assert!(CliError::Usage("--count must be at least 1".into()).source().is_none());
        let e = CliError::from(crate::interrupt::Interrupted);
        assert!(e.source().is_none());
    }

    #[cfg(feature = "torch")]
    #[test]
    fn train_names_the_run_first_when_given() {
        let e = CliError::Train {
            run: Some(PathBuf::from("runs/a")),
            source: crate::train::TrainError::Diverged { step: 5 },
        };
        assert_eq!(e.to_string(), "runs/a: the loss is not finite at step 5");
        assert!(matches!(
            source_as::<crate::train::TrainError>(&e),
            crate::train::TrainError::Diverged { step: 5 }
        ));
    }

    /// The subcommands return the typed variants, not a message.
    #[test]
    fn subcommands_keep_the_library_error() {
        use clap::Parser;

        let run = |args: &[&str]| {
            let cli = crate::cli::Cli::try_parse_from(std::iter::once("traj").chain(args.iter().copied()))
                .expect("the arguments parse");
            crate::cli::run(&cli).err().expect("the command fails")
        };
        // One revolution takes longer than a day at 1 AU.
        let e = run(&[
            "lambert", "--r1-m", "1.5e11,0", "--r2-m", "0,1.5e11", "--tof-s", "86400", "--revs", "1",
        ]);
        assert!(matches!(e, CliError::Lambert(_)), "{e:?}");
        source_as::<LambertError>(&e);

        let dir = tempfile::tempdir().expect("a temporary folder");
        let weights = dir.path().join("bad.trajw");
        std::fs::write(&weights, [0u8; 64]).expect("the file is written");
        let out = dir.path().join("out.trajw");
        let e = run(&[
            "export",
            "--weights",
            weights.to_str().expect("a UTF-8 path"),
            "--out",
            out.to_str().expect("a UTF-8 path"),
        ]);
        assert!(matches!(e, CliError::Weights { .. }), "{e:?}");
        assert!(
            e.to_string()
                .starts_with(&format!("{}: not a valid weight file: ", weights.display())),
            "{e}"
        );
        source_as::<FormatError>(&e);
        assert!(!out.exists());
    }
}
