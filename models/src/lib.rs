//! The shipped model: the one definition of the default weights.
//!
//! Every default goes through this crate: `traj generate` and `traj sample` without
//! `--weights`, the firmware's build script (which embeds [`F16_TRAJW`]), the QEMU tests
//! ([`f16_bytes`]), the host tests, the benches and the examples. Changing the shipped model
//! is a change of [`shipped_name!`] (and the folder it names under `models/`) plus
//! re-measuring the figures in the docs.
//!
//! The paths are absolute paths into the checkout this crate was built from
//! (`CARGO_MANIFEST_DIR` is `models/`), for the tests and the tools that read the files. The
//! f16 and f32 weights are also embedded ([`f16_bytes`], [`f32_bytes`],
//! [`low_thrust::f32_bytes`]): `traj` reads those when no `--weights` is given, so an
//! installed binary works with the checkout moved or gone. The index of the folders is
//! `models/README.md`.
//!
//! Model size 2 ([`size2`], NCSNv2 ngf 16) ships beside the default model with the same
//! files. No default uses it: pass its paths with `--run` or `--weights`, or embed its f16
//! file in the firmware with `TRAJ_WEIGHTS` on a part with 2 MiB of flash.
#![no_std]

/// The shipped model's folder name under `models/`, as a string literal (so that it can go
/// into `concat!` and `include_bytes!`). Its files are named `<name>-f16.trajw`,
/// `<name>-f32.trajw` and `<name>-f32.onnx`, as `traj train-and-export` writes them.
#[macro_export]
macro_rules! shipped_name {
    () => {
        "ncsnv2-ngf8-n64"
    };
}

/// `concat!` of the absolute path of the file `<name><suffix>` in the model folder `<name>`.
macro_rules! folder_file {
    ($suffix:literal, $($name:tt)+) => {
        concat!(env!("CARGO_MANIFEST_DIR"), "/", $($name)+, "/", $($name)+, $suffix)
    };
}

/// The paths of one model folder under `models/` whose name `$name` is a string literal (or
/// a macro that expands to one): the files every model folder has, named as `traj
/// train-and-export` writes them.
macro_rules! model_files {
    ($($name:tt)+) => {
        /// The folder name under `models/`.
        pub const NAME: &str = $($name)+;

        /// The folder relative to the repository root, for messages and docs: `models/<name>`.
        pub const REPO_PATH: &str = concat!("models/", $($name)+);

        /// Absolute path of the run folder: `checkpoint.safetensors` (at least the EMA
        /// weights), `config.toml`, `run.json`, `scaling.json`, `metrics.csv`, the model card
        /// `README.md`, `evaluation/` and the exports below. `traj sample --run` and `traj
        /// export --run` take it.
        pub const RUN_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/", $($name)+);

        /// Absolute path of the flat weights in f16 (what the firmware embeds): version 1 of
        /// the format in `core/src/weights/FORMAT.md`.
        pub const F16_TRAJW: &str  = folder_file!("-f16.trajw", $($name)+);

        /// Absolute path of the flat weights in f32, bit-identical to the trained EMA tensors
        /// (what `traj generate` and `traj sample` read).
        pub const F32_TRAJW: &str  = folder_file!("-f32.trajw", $($name)+);

        /// Absolute path of the ONNX export (opset 17, f32; inputs `x` `[B, 1, 6, n]` and
        /// `sigma` `[B]`).
        pub const F32_ONNX: &str  = folder_file!("-f32.onnx", $($name)+);

        /// The f32 file relative to the repository root, as messages and reports name the
        /// built-in copy: `models/<name>/<name>-f32.trajw`.
        pub const F32_REPO_PATH: &str = concat!("models/", $($name)+, "/", $($name)+, "-f32.trajw");
    };
}

/// A model's f32 weights embedded at build time, aligned to 16 bytes, with the accessor
/// `f32_bytes()`: what `traj` reads when no `--weights` is given, so that an installed binary
/// needs no checkout.
macro_rules! embedded_f32 {
    ($($name:tt)+) => {
        const F32_LEN: usize = include_bytes!(folder_file!("-f32.trajw", $($name)+)).len();
        static F32: $crate::Aligned16<F32_LEN> = $crate::Aligned16(*include_bytes!(folder_file!("-f32.trajw", $($name)+)));

        /// The bytes of [`F32_TRAJW`], embedded at build time and aligned to 16 bytes.
        pub fn f32_bytes() -> &'static [u8] {
            &F32.0
        }
    };
}

model_files!(shipped_name!());
embedded_f32!(shipped_name!());

/// A byte array aligned to 16 bytes, as `traj_core::weights::WeightsView::from_bytes` wants
/// its input.
#[repr(C, align(16))]
struct Aligned16<const N: usize>([u8; N]);

const F16_LEN: usize = include_bytes!(folder_file!("-f16.trajw", shipped_name!())).len();
static F16: Aligned16<F16_LEN> = Aligned16(*include_bytes!(folder_file!("-f16.trajw", shipped_name!())));

/// The bytes of [`F16_TRAJW`], embedded at build time and aligned to 16 bytes: the file the
/// firmware embeds, for comparing host traj-core with it bit for bit.
pub fn f16_bytes() -> &'static [u8] {
    &F16.0
}

/// Model size 2 at 64 nodes: NCSNv2 ngf 16 (465,873 parameters), trained with the one-run
/// recipe of the default job (`configs/scratch-sigma-0.001-curriculum-focus-40k.toml` with
/// `--ngf 16`), 347 noise levels from sigma 10 to 0.001. Its files are named like the
/// shipped model's; its card is `models/ncsnv2-ngf16-n64/README.md`. Its f16 file is
/// 936,916 bytes, too large for a 1 MiB-flash part with the firmware beside it.
pub mod size2 {
    model_files!("ncsnv2-ngf16-n64");
}

/// The low-thrust model: NCSNv2 ngf 8 on the low-thrust family's 16 x 32 images (the time,
/// state and costates of minimum-fuel Earth->Mars rendezvous at 32 nodes), trained on the
/// images of `traj low-thrust dataset` with `configs/low-thrust-ngf8-n32.toml`. Its weight
/// files record the family and the training window (format 1.2); `traj low-thrust generate`
/// reads its f32 file by default. Its card is `models/low-thrust-ngf8-n32/README.md`.
pub mod low_thrust {
    model_files!("low-thrust-ngf8-n32");
    embedded_f32!("low-thrust-ngf8-n32");
}
