//! The ONNX export (`traj_export::onnx`) against the tch forward pass.
//!
//! Models: tch's random initialisation (ngf 8 with 64 nodes, ngf 4 with 16 nodes, with the
//! IN++ parameters moved away from their init so that alpha, gamma and beta all matter) and
//! the shipped model's run folder (`traj_models::RUN_DIR`, EMA weights). Inputs: x uniform
//! in [0, 1], and also x + sigma N(0, 1) as Langevin sampling sees it, with sigma drawn
//! log-uniformly over the schedule's range; batch 1 and 4.
//!
//! Checks: tract-onnx reloads the written bytes and its score is within 1e-4 relative error
//! (max |onnx - tch| / max |tch|) of tch's; the same with onnxruntime after
//! `onnx.checker.check_model(full_check = True)`, when a python with onnx, onnxruntime and
//! numpy is found (`$TRAJ_PYTHON`, else `<repo>/.venv/bin/python`); otherwise that test
//! fails (`TRAJ_ALLOW_SKIP=1` skips it instead: `traj_test_support`). Run with `--nocapture` to see the errors and sizes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use tch::{Device, Tensor, nn};
use traj_export::NamedTensor;
use traj_export::onnx::{self, OnnxConfig, TractModel};
use traj_host::export::{named_tensors, tch_forward_f32};
use traj_host::model::{ModelConfig, Ncsnv2, parameter_count};
use traj_host::train::load_run;

/// The bound on max |onnx - tch| / max |tch|.
const TOLERANCE: f64 = 1e-4;

const RUN_DIR: &str = traj_models::RUN_DIR;
const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/onnx_check.py");

/// A deterministic generator (xorshift64*) for the inputs, independent of libtorch's global
/// one.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        // Box-Muller; 1 - u lies in (0, 1].
        let (u, v) = (1.0 - self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// One set of inputs: x `[batch, 1, 6, nodes]` and sigma `[batch]`.
struct Inputs {
    batch: usize,
    x: Vec<f32>,
    sigma: Vec<f32>,
}

/// x uniform in [0, 1] (plus sigma N(0, 1) when `noisy`), sigma log-uniform in
/// [sigma_min, sigma_max].
fn inputs(batch: usize, nodes: usize, sigma_range: (f64, f64), noisy: bool, seed: u64) -> Inputs {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let (lo, hi) = (sigma_range.0.ln(), sigma_range.1.ln());
    let sigma: Vec<f32> = (0..batch)
        .map(|_| (lo + (hi - lo) * rng.uniform()).exp() as f32)
        .collect();
    let per = 6 * nodes;
    let x = (0..batch * per)
        .map(|i| {
            let clean = rng.uniform();
            let noise = if noisy {
                f64::from(sigma[i / per]) * rng.normal()
            } else {
                0.0
            };
            (clean + noise) as f32
        })
        .collect();
    Inputs { batch, x, sigma }
}

/// Max |a - b| / max |b|, and the largest |a - b| / |b| over the elements with
/// |b| >= 1e-3 max |b|.
fn relative_errors(onnx: &[f32], tch: &[f32]) -> (f64, f64) {
    assert_eq!(onnx.len(), tch.len());
    let scale = tch.iter().fold(0f64, |m, v| m.max(f64::from(v.abs())));
    assert!(scale > 0.0 && scale.is_finite(), "tch output scale {scale}");
    let mut global = 0f64;
    let mut elementwise = 0f64;
    for (&a, &b) in onnx.iter().zip(tch) {
        let diff = (f64::from(a) - f64::from(b)).abs();
        assert!(diff.is_finite(), "onnx {a}, tch {b}");
        global = global.max(diff / scale);
        if f64::from(b.abs()) >= 1e-3 * scale {
            elementwise = elementwise.max(diff / f64::from(b.abs()));
        }
    }
    (global, elementwise)
}

/// tch's random init under a fixed seed, IN++ parameters perturbed (as in model_vs_pytorch).
fn random_model(ngf: i64, nodes: i64, seed: i64) -> (nn::VarStore, Ncsnv2) {
    // libtorch's generator is global and tests run in parallel: draw under a lock.
    static RNG: Mutex<()> = Mutex::new(());
    let _guard = RNG.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Ncsnv2::new(&vs.root(), &ModelConfig { ngf, nodes });
    tch::no_grad(|| {
        let (names, vars) = traj_host::train::sorted_variables(&vs);
        for (name, mut var) in names.into_iter().zip(vars) {
            if name.ends_with(".alpha") || name.ends_with(".gamma") {
                var.copy_(&(Tensor::randn_like(&var) * 0.3 + 1.0));
            } else if name.ends_with(".beta") {
                var.copy_(&(Tensor::randn_like(&var) * 0.3));
            }
        }
    });
    (vs, net)
}

/// The ONNX bytes of a tch model.
fn export(vs: &nn::VarStore, net: &Ncsnv2) -> Vec<u8> {
    let cfg = net.config();
    let config = OnnxConfig::new(cfg.ngf as usize, cfg.nodes as usize);
    let tensors = named_tensors(vs).unwrap();
    onnx::write(&onnx::ncsnv2_model(config, &tensors).unwrap()).unwrap()
}

/// Runs the export in tract on each input set, compares with tch, returns the worst errors.
fn check_tract(label: &str, net: &Ncsnv2, bytes: &[u8], cases: &[Inputs]) -> (f64, f64) {
    let nodes = net.config().nodes as usize;
    let mut worst = (0f64, 0f64);
    for case in cases {
        let model = TractModel::load(bytes, case.batch, nodes).unwrap();
        let got = model.run(&case.x, &case.sigma).unwrap();
        let want = tch_forward_f32(net, &case.x, &case.sigma, case.batch, nodes).unwrap();
        let (global, elementwise) = relative_errors(&got, &want);
        println!(
            "tract vs tch, {label}, batch {}: relative error {global:.3e} (elementwise {elementwise:.3e})",
            case.batch
        );
        assert!(
            global <= TOLERANCE,
            "{label}, batch {}: {global:e} > {TOLERANCE:e}",
            case.batch
        );
        worst = (worst.0.max(global), worst.1.max(elementwise));
    }
    worst
}

fn input_sets(nodes: usize, sigma_range: (f64, f64), seed: u64) -> Vec<Inputs> {
    vec![
        inputs(1, nodes, sigma_range, false, seed),
        inputs(4, nodes, sigma_range, false, seed + 1),
        inputs(4, nodes, sigma_range, true, seed + 2),
    ]
}

#[test]
fn tract_matches_tch_on_random_init() {
    let mut worst = (0f64, 0f64);
    for (ngf, nodes, seed) in [(8, 64, 1), (4, 16, 2)] {
        let (vs, net) = random_model(ngf, nodes, seed);
        let bytes = export(&vs, &net);
        let cases = input_sets(nodes as usize, (0.01, 10.0), seed as u64);
        let w = check_tract(&format!("random init ngf {ngf} nodes {nodes}"), &net, &bytes, &cases);
        worst = (worst.0.max(w.0), worst.1.max(w.1));
    }
    println!(
        "tract vs tch, random init: max relative error {:.3e} (elementwise {:.3e})",
        worst.0, worst.1
    );
}

#[test]
fn tract_matches_tch_on_the_trained_run() {
    let run = load_run(Path::new(RUN_DIR), Device::Cpu).unwrap();
    let bytes = export(&run.vs, &run.model);
    let s = &run.config.schedule;
    let cases = input_sets(run.config.model.nodes as usize, (s.sigma_min, s.sigma_max), 10);
    let worst = check_tract("trained run ngf 8 nodes 64", &run.model, &bytes, &cases);
    println!(
        "tract vs tch, trained run: max relative error {:.3e} (elementwise {:.3e})",
        worst.0, worst.1
    );
}

#[test]
fn named_tensors_are_the_varstore_and_exactly_what_the_graph_needs() {
    let (vs, net) = random_model(4, 16, 3);
    let tensors = named_tensors(&vs).unwrap();
    assert_eq!(tensors.len(), vs.variables().len());
    let total: usize = tensors.iter().map(NamedTensor::numel).sum();
    assert_eq!(total as i64, parameter_count(&vs));
    assert!(tensors.windows(2).all(|w| w[0].name < w[1].name), "sorted by name");
    // Bitwise the VarStore's values.
    let vars = vs.variables();
    for t in &tensors {
        let var = &vars[&t.name];
        let want: Vec<f32> = Vec::try_from(&var.reshape([-1])).unwrap();
        assert_eq!(t.data, want, "{}", t.name);
        let shape: Vec<usize> = var.size().iter().map(|&d| d as usize).collect();
        assert_eq!(t.shape, shape, "{}", t.name);
    }
    // The graph's list and the tch model's variables are the same set of names and shapes.
    let cfg = net.config();
    let mut specs = onnx::tensor_specs(OnnxConfig::new(cfg.ngf as usize, cfg.nodes as usize)).unwrap();
    specs.sort_by(|a, b| a.name.cmp(&b.name));
    let from_tch: Vec<(&str, &[usize])> = tensors.iter().map(|t| (t.name.as_str(), t.shape.as_slice())).collect();
    let from_graph: Vec<(&str, &[usize])> = specs.iter().map(|s| (s.name.as_str(), s.shape.as_slice())).collect();
    assert_eq!(from_tch, from_graph);
}

#[test]
fn tch_forward_f32_rejects_bad_shapes_without_panicking() {
    let (_vs, net) = random_model(2, 8, 4);
    let x = vec![0.5f32; 2 * 6 * 8];
    assert!(tch_forward_f32(&net, &x, &[1.0, 1.0], 2, 8).is_ok());
    assert!(tch_forward_f32(&net, &x[1..], &[1.0, 1.0], 2, 8).is_err());
    assert!(tch_forward_f32(&net, &x, &[1.0], 2, 8).is_err());
    assert!(tch_forward_f32(&net, &x, &[1.0, 1.0], 1, 16).is_err());
    assert!(tch_forward_f32(&net, &[], &[], 0, 8).is_err());
}

#[test]
fn onnx_file_size_is_the_weights_plus_a_small_graph() {
    for ngf in [8i64, 16] {
        let (vs, net) = random_model(ngf, 64, 5);
        let bytes = export(&vs, &net);
        let params = 1811 * ngf * ngf + 141 * ngf + 1;
        let weights = 4 * params as usize;
        println!(
            "ONNX size, ngf {ngf}, 64 nodes: {} bytes ({params} f32 parameters = {weights} bytes, graph and names {} bytes)",
            bytes.len(),
            bytes.len() - weights
        );
        assert!(bytes.len() > weights, "ngf {ngf}: {} bytes", bytes.len());
        // Nodes, names and attributes: the graph does not grow with ngf.
        assert!(bytes.len() < weights + 128 * 1024, "ngf {ngf}: {} bytes", bytes.len());
    }
}

/// A python that imports onnx, onnxruntime and numpy: `$TRAJ_PYTHON`, else the venv's.
fn python_with_onnx() -> Result<PathBuf, String> {
    let repo_venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    let candidates: Vec<PathBuf> = std::env::var_os("TRAJ_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([repo_venv])
        .collect();
    for python in &candidates {
        let ok = Command::new(python)
            .args(["-c", "import onnx, onnxruntime, numpy"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if ok {
            return Ok(python.clone());
        }
    }
    Err(format!(
        "no python with onnx, onnxruntime and numpy among {candidates:?} (run `cargo xtask setup`)"
    ))
}

/// A fresh, empty folder for one test.
fn scratch_dir(name: &str) -> PathBuf {
    traj_test_support::scratch_dir(&format!("onnx-export-{name}"))
}

/// Writes the model and, per input set, x, sigma and the tch score; runs onnx_check.py;
/// returns the worst (global, elementwise) errors it reports.
fn check_onnxruntime(python: &Path, label: &str, net: &Ncsnv2, bytes: &[u8], cases: &[Inputs]) -> (f64, f64) {
    let nodes = net.config().nodes as usize;
    let dir = scratch_dir(label);
    let model_path = dir.join("model.onnx");
    std::fs::write(&model_path, bytes).unwrap();
    let mut case_dirs = Vec::new();
    for (i, case) in cases.iter().enumerate() {
        let case_dir = dir.join(format!("case{i}"));
        std::fs::create_dir_all(&case_dir).unwrap();
        let want = tch_forward_f32(net, &case.x, &case.sigma, case.batch, nodes).unwrap();
        let shape = [case.batch, 1, 6, nodes];
        traj_host::npy::write_f32(&case_dir.join("x.npy"), &shape, &case.x).unwrap();
        traj_host::npy::write_f32(&case_dir.join("sigma.npy"), &[case.batch], &case.sigma).unwrap();
        traj_host::npy::write_f32(&case_dir.join("expected.npy"), &shape, &want).unwrap();
        case_dirs.push(case_dir);
    }
    let out = Command::new(python)
        .arg(SCRIPT)
        .arg(&model_path)
        .args(&case_dirs)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "onnx_check.py failed for {label}:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let reports: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(reports.len(), cases.len(), "one report per case:\n{stdout}");
    let mut worst = (0f64, 0f64);
    for (r, case) in reports.iter().zip(cases) {
        let global = r["global"].as_f64().unwrap();
        let elementwise = r["elementwise"].as_f64().unwrap();
        assert_eq!(r["batch"].as_u64(), Some(case.batch as u64));
        println!(
            "onnxruntime vs tch, {label}, batch {}: relative error {global:.3e} (elementwise {elementwise:.3e})",
            case.batch
        );
        assert!(
            global <= TOLERANCE,
            "{label}, batch {}: {global:e} > {TOLERANCE:e}",
            case.batch
        );
        worst = (worst.0.max(global), worst.1.max(elementwise));
    }
    worst
}

#[test]
fn onnx_checker_and_onnxruntime_agree_with_tch() {
    let python = match python_with_onnx() {
        Ok(p) => p,
        Err(why) => {
            traj_test_support::missing_tool("onnx_checker_and_onnxruntime_agree_with_tch", &why);
            return;
        }
    };
    let mut worst = (0f64, 0f64);
    let run = load_run(Path::new(RUN_DIR), Device::Cpu).unwrap();
    let s = &run.config.schedule;
    let cases = input_sets(run.config.model.nodes as usize, (s.sigma_min, s.sigma_max), 20);
    let bytes = export(&run.vs, &run.model);
    let w = check_onnxruntime(&python, "trained-ngf8-n64", &run.model, &bytes, &cases);
    worst = (worst.0.max(w.0), worst.1.max(w.1));

    let (vs, net) = random_model(4, 16, 6);
    let bytes = export(&vs, &net);
    let w = check_onnxruntime(
        &python,
        "random-ngf4-n16",
        &net,
        &bytes,
        &input_sets(16, (0.01, 10.0), 30),
    );
    worst = (worst.0.max(w.0), worst.1.max(w.1));
    println!(
        "onnxruntime vs tch: max relative error {:.3e} (elementwise {:.3e})",
        worst.0, worst.1
    );
}
