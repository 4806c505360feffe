//! What libtorch `traj` is linked against and what it can use (for `traj info`).

use serde_json::{Value, json};

/// A JSON summary of the linked libtorch: the PyTorch version it came from, whether its CUDA
/// library is linked, whether CUDA is available and how many CUDA devices there are, and the
/// CPU thread pools.
///
/// tch exposes no libtorch version at run time, so `torch_version` is the `__version__` of the
/// PyTorch whose `torch/lib` was linked, read from its `version.py` when `traj` was built
/// (empty if unknown); `tch_expects` is the version tch 0.26 is written for.
pub fn libtorch_summary() -> Value {
    let cuda_available = tch::Cuda::is_available();
    json!({
        "torch_version": env!("TRAJ_TORCH_VERSION"),
        "tch_expects": "2.13.0",
        "libtorch_lib": env!("TRAJ_LIBTORCH_LIB"),
        "cuda_linked": env!("TRAJ_TORCH_CUDA_LINKED") == "true",
        "cuda_available": cuda_available,
        "cuda_device_count": tch::Cuda::device_count(),
        "cudnn_available": cuda_available && tch::Cuda::cudnn_is_available(),
        "num_threads": tch::get_num_threads(),
        "num_interop_threads": tch::get_num_interop_threads(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_has_the_fields_and_sane_values() {
        let s = libtorch_summary();
        assert!(s["cuda_available"].is_boolean());
        let count = s["cuda_device_count"].as_i64().unwrap();
        assert!(count >= 0);
        assert_eq!(s["cuda_available"].as_bool().unwrap(), count > 0);
        assert!(s["num_threads"].as_i64().unwrap() >= 1);
        let version = s["torch_version"].as_str().unwrap();
        if !version.is_empty() {
            assert!(
                version.starts_with("2.13.0"),
                "torch {version}, tch 0.26 expects 2.13.0"
            );
        }
    }
}
