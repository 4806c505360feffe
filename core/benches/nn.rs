//! NCSNv2 forward-pass benchmark for `traj-core` (criterion): one forward, batch 1, one
//! thread, ngf 8, 64 nodes, with f32 and with f16 weights.
//!
//! Run: `cargo bench -p traj-core --bench nn` (portable x86-64 code, SSE2), and with
//! `RUSTFLAGS="-C target-cpu=native"` for this machine's AVX-512. Throughput is reported in
//! FLOP/s ("elem/s"): one forward is 29,073,408 FLOP counted densely (2 per multiply-add of
//! every convolution tap, padding included, as a dense engine such as onnxruntime computes
//! them; norms, activations and pooling not counted). The peer to beat is onnxruntime at
//! 1.03 ms per forward with one thread (onnxruntime 1.32 on the exported ONNX, 2-core x86-64).
//!
//! The weights are random with PyTorch's initial scales (the timing does not depend on the
//! values beyond the share of negative ELU inputs, which this keeps near one half).
//!
//! Measured on the 2-core x86-64 dev VM (Sapphire Rapids, shared with a training job, so
//! wall times are inflated; the CPU time of the forward thread over 500 passes, best of 5, in
//! brackets):
//!
//! | build | f32 weights | f16 weights |
//! | --- | --- | --- |
//! | portable (SSE2) | 1.30 ms (1.04 ms CPU, 28 GFLOP/s) | 1.25 ms (1.10 ms CPU) |
//! | `-C target-cpu=native` (AVX-512) | 0.73 ms (0.62 ms CPU, 47 GFLOP/s) | 0.79 ms (0.65 ms CPU) |
//!
//! A plain multiply-add loop peaks at 36 GFLOP/s on SSE2 (no FMA in the baseline) and an FMA
//! loop at 114 GFLOP/s with AVX-512 (LLVM's 256-bit vectors): the portable forward reaches
//! about 78 % of its peak, the native one 41 % (it multiplies and adds separately, as Rust
//! does without `mul_add`, which `no_std` lacks).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use traj_core::nn::Ncsnv2;
use traj_core::weights::layout::LAYOUT;
use traj_core::weights::{Shape, Tensor, TensorData};

const NGF: usize = 8;
const NODES: usize = 64;

/// Random weights for every tensor (Knuth's MMIX LCG): convolutions U(-1/sqrt(fan_in), ..),
/// IN++ alpha and gamma near 1, beta near 0.
fn weights(ngf: u32) -> Vec<(&'static str, Vec<u32>, Vec<f32>)> {
    let mut s = 0x5eed_u64;
    let mut next = move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    LAYOUT
        .iter()
        .map(|e| {
            let shape = e.shape(ngf).expect("layout shape");
            let dims = shape.dims().to_vec();
            let numel = shape.numel().expect("numel") as usize;
            let name = e.name();
            let v: Vec<f32> = if name.ends_with(".alpha") || name.ends_with(".gamma") {
                (0..numel).map(|_| 1.0 + 0.02 * next()).collect()
            } else if name.ends_with(".beta") {
                vec![0.0; numel]
            } else {
                let fan_in: u32 = if dims.len() == 4 {
                    dims[1..].iter().product()
                } else {
                    dims[0]
                };
                let bound = 1.0 / (fan_in as f32).sqrt();
                (0..numel).map(|_| bound * next()).collect()
            };
            (name, dims, v)
        })
        .collect()
}

fn forward_group(c: &mut Criterion) {
    let w32 = weights(NGF as u32);
    let w16: Vec<(&str, Vec<u32>, Vec<half::f16>)> = w32
        .iter()
        .map(|(n, d, v)| (*n, d.clone(), v.iter().map(|&x| half::f16::from_f32(x)).collect()))
        .collect();
    let net32 = Ncsnv2::from_tensors(NGF, NODES, |name| {
        let (_, d, v) = w32.iter().find(|(n, _, _)| *n == name)?;
        Some(Tensor {
            shape: Shape::new(d)?,
            data: TensorData::F32(v),
        })
    })
    .expect("f32 network");
    let net16 = Ncsnv2::from_tensors(NGF, NODES, |name| {
        let (_, d, v) = w16.iter().find(|(n, _, _)| *n == name)?;
        Some(Tensor {
            shape: Shape::new(d)?,
            data: TensorData::F16(v),
        })
    })
    .expect("f16 network");

    // A noisy image at a mid noise level: data in [0, 1] plus noise.
    let mut s = 7u64;
    let x: Vec<f32> = (0..6 * NODES)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    let mut scratch = vec![0.0f32; Ncsnv2::scratch_len(NGF, NODES)];
    let mut out = vec![0.0f32; 6 * NODES];

    let flops = Ncsnv2::dense_flops(NGF as u32, NODES as u64);
    assert_eq!(flops, 29_073_408, "the count the module docs state");
    let mut g = c.benchmark_group("nn");
    g.throughput(Throughput::Elements(flops));
    g.bench_function("ncsnv2_forward_ngf8_n64_f32", |b| {
        b.iter(|| {
            net32
                .forward(black_box(&x), black_box(0.5), &mut scratch, &mut out)
                .expect("forward");
            black_box(&out);
        })
    });
    g.bench_function("ncsnv2_forward_ngf8_n64_f16", |b| {
        b.iter(|| {
            net16
                .forward(black_box(&x), black_box(0.5), &mut scratch, &mut out)
                .expect("forward");
            black_box(&out);
        })
    });
    g.finish();
}

criterion_group!(benches, forward_group);
criterion_main!(benches);
