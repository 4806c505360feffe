//! traj-core's allocation-free NCSNv2 forward (`traj_core::nn::Ncsnv2`) against the tch model
//! on the same trained weights: the shipped model (`traj_models::RUN_DIR`, ngf 8, 64
//! nodes, EMA weights) and model size 2 (`traj_models::size2::RUN_DIR`, ngf 16), written to a flat weights file by `traj_export::flat::write` and read
//! back with `WeightsView`, as the firmware would.
//!
//! Inputs are fresh each run (seeded): x = u + sigma z, u ~ U[0, 1], z ~ N(0, 1), batch 1, at
//! sigmas from 10 down to 0.001. The measure is the relative error max|a - b| / max|b| over
//! the 6 x 64 score, b from tch:
//! - f32 file: traj-core against tch on the same f32 weights, at most 1e-5;
//! - f16 file: traj-core widening the f16 weights against tch on the same weights rounded to
//!   f16 and back (`to_kind(Half).to_kind(Float)` in the VarStore), at most 1e-5;
//! - f32 file: traj-core against tract-onnx running the ONNX export of the same weights
//!   (written in memory by `traj_export::onnx`), at most 1e-5.
//!
//! Run with `--nocapture` to see the largest error per case.

use std::path::PathBuf;

use tch::{Device, Kind, Tensor};
use traj_core::nn::Ncsnv2;
use traj_core::weights::{Dtype, WeightsView};
use traj_export::{flat, onnx};
use traj_host::export::{flat_header, named_tensors};
use traj_host::train::{LoadedRun, load_run, sorted_variables};

/// The largest relative error allowed.
const TOLERANCE: f64 = 1e-5;

/// Noise levels spanning the shipped schedule (sigma_1 = 10 .. sigma_L = 0.001).
const SIGMAS: [f32; 9] = [10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001];

/// Inputs per noise level.
const PER_SIGMA: usize = 3;

/// Rounds every variable of the run to f16 and back, in place (what the f16 file stores).
fn round_to_f16(run: &LoadedRun) {
    let (_, tensors) = sorted_variables(&run.vs);
    tch::no_grad(|| {
        for mut t in tensors {
            let rounded = t.to_kind(Kind::Half).to_kind(Kind::Float);
            t.copy_(&rounded);
        }
    });
}

/// Runs every case through both engines; returns the largest relative error seen.
fn compare(run: &LoadedRun, dtype: Dtype, seed: i64) -> f64 {
    let nodes = run.config.model.nodes as usize;
    let tensors = named_tensors(&run.vs).expect("the run's variables");
    let bytes = flat::write(&flat_header(run).expect("the run's header"), &tensors, dtype).expect("flat file");
    let aligned = flat::AlignedBytes::copy_from(&bytes);
    let view = WeightsView::from_bytes(aligned.as_slice()).expect("valid weights file");
    assert_eq!(view.dtype(), dtype);
    let net = Ncsnv2::new(&view).expect("network from the file");
    let mut scratch = vec![0.0f32; Ncsnv2::scratch_len(net.ngf(), net.nodes())];
    let mut core_out = vec![0.0f32; 6 * nodes];
    // tract on the ONNX export of the same (f32) weights, for the f32 file only.
    let tract = (dtype == Dtype::F32).then(|| {
        let cfg = onnx::OnnxConfig::new(run.config.model.ngf as usize, nodes);
        let bytes = onnx::write(&onnx::ncsnv2_model(cfg, &tensors).expect("ONNX model")).expect("ONNX bytes");
        onnx::TractModel::load(&bytes, 1, nodes).expect("tract loads the export")
    });

    tch::manual_seed(seed);
    let mut worst = 0.0f64;
    for &sigma in &SIGMAS {
        for _ in 0..PER_SIGMA {
            let x = Tensor::rand([1, 1, 6, nodes as i64], (Kind::Float, Device::Cpu))
                + Tensor::randn([1, 1, 6, nodes as i64], (Kind::Float, Device::Cpu)) * f64::from(sigma);
            let want = tch::no_grad(|| run.model.forward(&x, &Tensor::from_slice(&[sigma])));
            let want = Vec::<f32>::try_from(want.reshape([-1])).expect("tch output");
            let xv = Vec::<f32>::try_from(x.reshape([-1])).expect("input");
            net.forward(&xv, sigma, &mut scratch, &mut core_out)
                .expect("traj-core forward");
            let scale = want.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
            let diff = want
                .iter()
                .zip(&core_out)
                .fold(0.0f64, |m, (&a, &b)| m.max((f64::from(a) - f64::from(b)).abs()));
            assert!(scale > 0.0 && scale.is_finite(), "tch output scale {scale}");
            let rel = diff / scale;
            eprintln!("{dtype:?} sigma {sigma:>5}: max|score| {scale:.4e}, relative error {rel:.3e}");
            assert!(
                rel <= TOLERANCE,
                "{dtype:?} sigma {sigma}: relative error {rel:.3e} > {TOLERANCE:e}"
            );
            worst = worst.max(rel);
            if let Some(t) = &tract {
                let theirs = t.run(&xv, &[sigma]).expect("tract run");
                let scale = theirs.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
                let diff = theirs
                    .iter()
                    .zip(&core_out)
                    .fold(0.0f64, |m, (&a, &b)| m.max((f64::from(a) - f64::from(b)).abs()));
                let rel = diff / scale;
                eprintln!("{dtype:?} sigma {sigma:>5}: traj-core vs tract relative error {rel:.3e}");
                assert!(
                    rel <= TOLERANCE,
                    "tract sigma {sigma}: relative error {rel:.3e} > {TOLERANCE:e}"
                );
            }
        }
    }
    worst
}

/// Checks the run folder `dir` (of width `ngf` at 64 nodes): its shipped flat files are its EMA
/// weights byte for byte, and traj-core on f32 and f16 weights matches tch.
fn check_run(dir: &str, ngf: i64, f32_file: &str, f16_file: &str) {
    let run = load_run(&PathBuf::from(dir), Device::Cpu).expect("the run loads");
    assert_eq!((run.config.model.ngf, run.config.model.nodes), (ngf, 64));
    let tensors = named_tensors(&run.vs).expect("the run's variables");
    let header = flat_header(&run).expect("the run's header");
    for (dtype, file) in [(Dtype::F32, f32_file), (Dtype::F16, f16_file)] {
        // The shipped files are format 1.0; the writer makes the same bytes in that version.
        let v10 = traj_core::weights::Version { major: 1, minor: 0 };
        let bytes = flat::write_as(v10, &header, &tensors, dtype).expect("flat file");
        let shipped = std::fs::read(file).expect("the shipped flat file");
        assert!(bytes == shipped, "{file} is not the EMA weights of {dir} in {dtype:?}");
    }
    let worst32 = compare(&run, Dtype::F32, 5);
    // The f16 file holds the weights rounded once to f16; tch gets the same rounding, which
    // must visibly change its output (else the f16 comparison would repeat the f32 one).
    tch::manual_seed(7);
    let probe = Tensor::rand([1, 1, 6, 64], (Kind::Float, Device::Cpu));
    let sigma = Tensor::from_slice(&[0.1f32]);
    let before = tch::no_grad(|| run.model.forward(&probe, &sigma));
    round_to_f16(&run);
    let after = tch::no_grad(|| run.model.forward(&probe, &sigma));
    let change = (&after - &before).abs().max().double_value(&[]) / before.abs().max().double_value(&[]);
    eprintln!("f16 rounding of the weights changes tch's score by {change:.3e} (relative)");
    assert!(change > 1e-5, "rounding to f16 changed tch's output by only {change:e}");
    let worst16 = compare(&run, Dtype::F16, 6);
    eprintln!("largest relative error: f32 weights {worst32:.3e}, f16 weights {worst16:.3e}");
}

#[test]
fn core_forward_matches_tch_with_f32_and_f16_weights() {
    check_run(traj_models::RUN_DIR, 8, traj_models::F32_TRAJW, traj_models::F16_TRAJW);
}

#[test]
fn core_forward_matches_tch_for_model_size_2() {
    use traj_models::size2;
    check_run(size2::RUN_DIR, 16, size2::F32_TRAJW, size2::F16_TRAJW);
}
