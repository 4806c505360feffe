//! The tch NCSNv2 against the reference architecture in PyTorch (`pytorch_reference.py`, a
//! self-contained re-implementation of ermongroup/ncsnv2 with the same parameter names).
//!
//! Each case saves the Rust model's VarStore as safetensors, lets PyTorch load it by name with
//! `strict=True` (so every name and shape must match), runs both on the same input and sigma
//! and compares the outputs.
//!
//! The python is `$TRAJ_PYTHON`, else `<repo>/.venv/bin/python`; when neither imports torch
//! the tests fail (`TRAJ_ALLOW_SKIP=1` skips them instead: `traj_test_support`).
//!
//! The timings of the tch model against PyTorch's are benchmarks, not tests:
//! `cargo bench -p traj-host --bench peers -- forward train`, and `--bench parts` for where a
//! training step's time goes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use tch::{Device, Kind, Tensor, nn};
use traj_host::model::{ModelConfig, Ncsnv2, parameter_count};

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/pytorch_reference.py");

/// Why the PyTorch comparisons cannot run.
const NO_TORCH: &str = "no python that imports torch ($TRAJ_PYTHON, else <repo>/.venv/bin/python; the set-up's venv)";

/// A python that imports torch: `$TRAJ_PYTHON`, else `<repo>/.venv/bin/python`.
fn python_with_torch() -> Option<PathBuf> {
    let repo_venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    let candidates = std::env::var_os("TRAJ_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([repo_venv]);
    for python in candidates {
        let ok = Command::new(&python)
            .args(["-c", "import torch"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if ok {
            return Some(python);
        }
    }
    None
}

/// A fresh, empty folder for one test.
fn scratch_dir(name: &str) -> PathBuf {
    traj_test_support::scratch_dir(&format!("model-vs-pytorch-{name}"))
}

/// Builds the Rust model, moves the IN++ parameters away from their init (so that alpha,
/// gamma and beta all matter), and draws a noisy input with one sigma per sample.
fn model_and_inputs(ngf: i64, nodes: i64, sigmas: &[f32], seed: i64) -> (nn::VarStore, Ncsnv2, Tensor, Tensor) {
    // libtorch's generator is global and the tests run in parallel: draw under a lock so
    // that each case sees the same numbers on every run.
    static RNG: Mutex<()> = Mutex::new(());
    let _guard = RNG.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Ncsnv2::new(&vs.root(), &ModelConfig { ngf, nodes });
    tch::no_grad(|| {
        // In name order: `variables()` is a HashMap, whose order changes from run to run.
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        for (name, mut var) in vars {
            if name.ends_with(".alpha") || name.ends_with(".gamma") {
                var.copy_(&(Tensor::randn_like(&var) * 0.3 + 1.0));
            } else if name.ends_with(".beta") {
                var.copy_(&(Tensor::randn_like(&var) * 0.3));
            }
        }
    });
    let b = sigmas.len() as i64;
    let sigma = Tensor::from_slice(sigmas);
    let clean = Tensor::rand([b, 1, 6, nodes], (Kind::Float, Device::Cpu));
    let x = &clean + Tensor::randn_like(&clean) * sigma.view([b, 1, 1, 1]);
    (vs, net, x, sigma)
}

/// Max |rust - torch| / max |torch| and the largest elementwise relative error among the
/// elements with |torch| >= 1e-3 max |torch|.
fn relative_errors(rust: &Tensor, torch: &Tensor) -> (f64, f64) {
    let scale = torch.abs().max().double_value(&[]);
    let diff = (rust - torch).abs();
    let global = diff.max().double_value(&[]) / scale;
    let mask = torch.abs().ge(1e-3 * scale);
    let elementwise = (&diff / torch.abs().clamp_min(1e-30))
        .masked_select(&mask)
        .max()
        .double_value(&[]);
    (global, elementwise)
}

fn compare_case(python: &Path, ngf: i64, nodes: i64, sigmas: &[f32], seed: i64) -> f64 {
    let (vs, net, x, sigma) = model_and_inputs(ngf, nodes, sigmas, seed);
    let dir = scratch_dir(&format!("f{ngf}-n{nodes}"));
    let (weights, inputs, out) = (
        dir.join("weights.safetensors"),
        dir.join("inputs.safetensors"),
        dir.join("out.safetensors"),
    );
    vs.save(&weights).unwrap();
    Tensor::write_safetensors(&[("x", &x), ("sigma", &sigma)], &inputs).unwrap();

    let status = Command::new(python)
        .arg(SCRIPT)
        .args([&weights, &inputs, &out])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "pytorch_reference.py failed:\n{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let torch_out = Tensor::read_safetensors(&out)
        .unwrap()
        .into_iter()
        .find(|(name, _)| name == "out")
        .expect("`out` in the reference's output")
        .1;
    let rust_out = tch::no_grad(|| net.forward(&x, &sigma));
    assert_eq!(rust_out.size(), torch_out.size());
    let (global, elementwise) = relative_errors(&rust_out, &torch_out);
    println!(
        "ngf {ngf}, n {nodes}, batch {}: {} parameters, max |rust - torch| / max |torch| = \
         {global:.3e}, max elementwise relative error (|torch| >= 1e-3 max) = {elementwise:.3e}",
        sigmas.len(),
        parameter_count(&vs),
    );
    assert!(
        global <= 1e-5,
        "relative error {global:e} > 1e-5 (ngf {ngf}, n {nodes})"
    );
    let _ = std::fs::remove_dir_all(&dir);
    global
}

#[test]
fn forward_matches_pytorch() {
    let Some(python) = python_with_torch() else {
        traj_test_support::missing_tool("forward_matches_pytorch", NO_TORCH);
        return;
    };
    let mut worst = 0.0f64;
    worst = worst.max(compare_case(&python, 8, 64, &[10.0, 1.0, 0.1, 0.01], 11));
    worst = worst.max(compare_case(&python, 16, 16, &[5.0, 0.3, 0.02], 12));
    worst = worst.max(compare_case(&python, 8, 256, &[2.0, 0.05], 13));
    println!("worst max relative error: {worst:.3e}");
}

/// A name or shape that differs makes PyTorch's strict load fail: the check has teeth.
#[test]
fn pytorch_rejects_a_renamed_variable() {
    let Some(python) = python_with_torch() else {
        traj_test_support::missing_tool("pytorch_rejects_a_renamed_variable", NO_TORCH);
        return;
    };
    let (vs, _net, x, sigma) = model_and_inputs(4, 16, &[1.0], 3);
    let dir = scratch_dir("renamed");
    let mut named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    for (name, _) in named.iter_mut() {
        if name == "refine4.output_convs.3_2_conv.weight" {
            *name = "refine4.output_convs.3_2_conv.weights".into();
        }
    }
    let weights = dir.join("weights.safetensors");
    let inputs = dir.join("inputs.safetensors");
    Tensor::write_safetensors(&named, &weights).unwrap();
    Tensor::write_safetensors(&[("x", &x), ("sigma", &sigma)], &inputs).unwrap();
    let out = Command::new(python)
        .arg(SCRIPT)
        .args([&weights, &inputs, &dir.join("out.safetensors")])
        .output()
        .unwrap();
    assert!(!out.status.success(), "a renamed variable must fail the strict load");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("3_2_conv.weight"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
