//! Bakes the libtorch library directory into the `traj` binary as an rpath, so that it runs
//! without `LD_LIBRARY_PATH`, keeps libtorch's CUDA library linked (so a GPU is found when
//! there is one), and records which PyTorch it was built against.
//!
//! `torch-sys` declares `links = "tch"` and prints `cargo:libtorch_lib=<dir>`; cargo hands
//! that to the build scripts of crates that depend on `torch-sys` directly as
//! `DEP_TCH_LIBTORCH_LIB`. With `LIBTORCH_USE_PYTORCH=1` (set by `cargo xtask`), `<dir>` is
//! the `torch/lib` folder of the project's `.venv`.
//!
//! Sets, for the crate's code (`env!`):
//! - `TRAJ_LIBTORCH_LIB`: that directory (empty when unknown);
//! - `TRAJ_TORCH_VERSION`: `__version__` from `<dir>/../version.py` (empty when unknown);
//! - `TRAJ_TORCH_CUDA_LINKED`: `true` when `libtorch_cuda.so` was there and is linked.

use std::path::Path;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if std::env::var_os("CARGO_FEATURE_TORCH").is_none() {
        // The inference-only build links no libtorch.
        println!("cargo:rustc-env=TRAJ_LIBTORCH_LIB=");
        println!("cargo:rustc-env=TRAJ_TORCH_VERSION=");
        println!("cargo:rustc-env=TRAJ_TORCH_CUDA_LINKED=false");
        return;
    }
    let lib_dir = std::env::var("DEP_TCH_LIBTORCH_LIB").unwrap_or_default();
    if lib_dir.is_empty() {
        println!(
            "cargo:warning=DEP_TCH_LIBTORCH_LIB is not set (torch-sys printed no libtorch_lib), \
             so `traj` gets no rpath to libtorch and needs LD_LIBRARY_PATH=<torch>/lib at run \
             time. Build through `cargo xtask ...`, which sets LIBTORCH_USE_PYTORCH=1 and the \
             project's .venv."
        );
        println!("cargo:rustc-env=TRAJ_LIBTORCH_LIB=");
        println!("cargo:rustc-env=TRAJ_TORCH_VERSION=");
        println!("cargo:rustc-env=TRAJ_TORCH_CUDA_LINKED=false");
        return;
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib_dir}");
    // Keep libtorch_cuda as a dependency although no symbol of it is used directly: torch-sys
    // asks for -ltorch_cuda, but the linker's --as-needed drops it, and then
    // `tch::Cuda::is_available()` is false even on a GPU machine. (rust-lld, the default
    // linker, has no --copy-dt-needed-entries, so name the library itself.)
    let cuda_linked = Path::new(&lib_dir).join("libtorch_cuda.so").exists();
    if cuda_linked {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-ltorch_cuda");
        println!("cargo:rustc-link-arg=-Wl,--as-needed");
    }
    println!("cargo:rustc-env=TRAJ_TORCH_CUDA_LINKED={cuda_linked}");
    println!("cargo:rustc-env=TRAJ_LIBTORCH_LIB={lib_dir}");

    let version_py = Path::new(&lib_dir).join("..").join("version.py");
    println!("cargo:rerun-if-changed={}", version_py.display());
    let version = std::fs::read_to_string(&version_py)
        .ok()
        .and_then(|text| parse_version(&text))
        .unwrap_or_default();
    println!("cargo:rustc-env=TRAJ_TORCH_VERSION={version}");
}

/// The value of the `__version__ = '...'` line of PyTorch's `version.py`.
fn parse_version(text: &str) -> Option<String> {
    text.lines().find_map(|line| {
        let rest = line.trim().strip_prefix("__version__")?.trim_start();
        let quoted = rest.strip_prefix('=')?.trim();
        Some(quoted.trim_matches(|c| c == '\'' || c == '"').to_owned())
    })
}
