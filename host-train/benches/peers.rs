//! The peer benchmarks of the core-inference and training issues, each section in one run,
//! printed as tables with ratios.
//!
//! `cargo bench -p traj-host --bench peers [-- forward|batch|train] [--json FILE]`
//! (`cargo xtask bench --peers` sets the environment up). Build with
//! `RUSTFLAGS="-C target-cpu=native"` for this machine's AVX-512 (the fast host path); the
//! default build is the portable x86-64 code (SSE2), the same source the M4F compiles.
//!
//! **forward** (one thread, batch 1, ngf 8, 64 nodes, the shipped model, `traj_models::RUN_DIR`):
//! traj-core on the f32 and f16 flat files, tract-onnx and onnxruntime on the exported ONNX,
//! and tch on the run's checkpoint. traj-core runs its host fast path (the AVX2 kernel picked
//! at run time, `traj_core::nn::host_simd`) and, as a separate row, the portable path that
//! the M4F compiles (SSE2 on x86-64). Rounds of `REPS` calls are interleaved across the
//! engines so that a load on the shared machine hits all of them alike; onnxruntime's round
//! runs in a Python child process (`ort_forward.py`, its start-up not timed).
//! The table gives the median of the rounds' mean time per call, the achieved GFLOP/s for the
//! dense count [`Ncsnv2::dense_flops`], its fraction of this build's measured peak (a loop of
//! independent multiply-adds: fused with FMA where the build has it, else a multiply and an
//! add), and the time relative to onnxruntime. It ends with one full 64-node sample (the
//! model's own schedule from the weights header) on traj-core with f32 and with f16 weights. Every engine's output is first
//! checked against traj-core's on the same input (relative error printed).
//!
//! **batch** (batches of 1, 32 and 100 samples, one and two threads, the shipped model):
//! the cost of a score evaluation when a sampler evaluates many samples per call, as a
//! designer asking for a launch window's worth of guesses does. traj-core's batched kernels
//! (`traj_core::nn::batch`, the default of `traj sample`) take 16 samples per pass, the
//! groups split over the threads; its per-sample path (the firmware's code) runs the batch's
//! forward passes one after the other, split over the threads (each with its own scratch);
//! tch gets the batch as one tensor (`tch::set_num_threads`), onnxruntime
//! too (`intra_op_num_threads`, in the child). Same interleaved rounds as **forward**; the
//! table gives the time per call, per sample, the implied time of a full sample of the
//! shipped schedule (1,736 evaluations), the achieved GFLOP/s and its fraction of the
//! two-core AVX-512 FMA peak (both cores running the FMA loop, measured in the same run).
//! It ends with whole samples as `traj sample` draws them (noise and Langevin updates
//! included): 32 and 100 trajectories on the batched kernels, 32 on the exact path.
//!
//! **train** (two threads, as the paper's peer figures): `traj train` for ngf 8, batch 128
//! against PyTorch's DSM + Adam step (`pytorch_reference.py --bench`), and `traj sample
//! --engine tch` for a batch of 32 with the paper's schedule against the same loop in PyTorch
//! (`--bench-sample`). Our side runs the real command-line tool (what a user times).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde_json::{Value, json};
use tch::Device;
use traj_core::langevin::{self, SamplerSettings};
use traj_core::nn::batch::{self, BatchScratch, Isa, LANES, Lanes};
use traj_core::nn::{Ncsnv2, host_simd};
use traj_core::rng::NoiseStream;
use traj_core::weights::WeightsView;
use traj_export::flat::AlignedBytes;
use traj_export::onnx::TractModel;
use traj_host::export::tch_forward_f32;
use traj_host::train::load_run;

const NODES: usize = 64;
/// Interleaved timing rounds per engine; the table shows the median.
const ROUNDS: usize = 7;
/// Calls per round (about 0.2 to 1 s per round and engine).
const REPS: usize = 200;
/// The batch table's batch sizes and thread counts.
const BATCHES: [usize; 3] = [1, 32, 100];
const THREADS: [usize; 2] = [1, 2];
/// Interleaved timing rounds of the batch table.
const BATCH_ROUNDS: usize = 5;
/// Score evaluations of a full sample of the shipped schedule (347 levels x 5 + denoising).
const FULL_EVALUATIONS: f64 = 1736.0;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn model_dir() -> PathBuf {
    PathBuf::from(traj_models::RUN_DIR)
}

fn python() -> PathBuf {
    std::env::var_os("VIRTUAL_ENV").map_or_else(|| PathBuf::from("python3"), |v| PathBuf::from(v).join("bin/python"))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn read_aligned(path: &Path) -> AlignedBytes {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    AlignedBytes::copy_from(&bytes)
}

/// Runs a child and parses the last line of its stdout as JSON.
fn json_of(cmd: &mut Command) -> Value {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .unwrap_or("");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{cmd:?}: no JSON line ({e}):\n{stdout}"))
}

/// `acc = acc * m + c` on `LANES` independent lanes (2 FLOP each), `ITERS` times, the
/// accumulators kept in registers (12 vector registers' worth, enough independent chains to
/// cover the latency); GFLOP/s of the best of three. `fma`: fused (`mul_add`), else a
/// multiply and an add.
#[inline(always)]
fn multiply_add_loop<const LANES: usize>(fma: bool) -> f64 {
    const ITERS: usize = 4_000_000;
    let mut best = 0.0f64;
    for _ in 0..3 {
        let mut acc = std::hint::black_box([1.0f32; LANES]);
        let (m, c) = (std::hint::black_box(0.999_999f32), std::hint::black_box(1e-6f32));
        let start = Instant::now();
        for _ in 0..ITERS {
            for a in acc.iter_mut() {
                *a = if fma { a.mul_add(m, c) } else { *a * m + c };
            }
        }
        std::hint::black_box(&acc);
        best = best.max(2.0 * (LANES * ITERS) as f64 / start.elapsed().as_secs_f64() / 1e9);
    }
    best
}

#[target_feature(enable = "avx2,fma")]
fn peak_avx2_fma() -> f64 {
    multiply_add_loop::<96>(true)
}

#[target_feature(enable = "avx512f,fma")]
fn peak_avx512_fma() -> f64 {
    multiply_add_loop::<192>(true)
}

/// This core's f32 peaks in GFLOP/s: `(name, GFLOP/s)` for the baseline SSE2 multiply + add
/// and, where the CPU has them, FMA with 256-bit (AVX2) and 512-bit (AVX-512) vectors.
fn peaks_gflops() -> Vec<(&'static str, f64)> {
    let mut v = vec![("SSE2 multiply + add", multiply_add_loop::<48>(false))];
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked on the line above).
        v.push(("AVX2 FMA", unsafe { peak_avx2_fma() }));
    }
    if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX-512F and FMA (checked on the line above).
        v.push(("AVX-512 FMA", unsafe { peak_avx512_fma() }));
    }
    v
}

/// Both cores' AVX-512 FMA peak in GFLOP/s: the FMA loop on two threads at once (0 when the
/// CPU has no AVX-512).
fn two_core_peak_avx512() -> f64 {
    if !(std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma")) {
        return 0.0;
    }
    std::thread::scope(|s| {
        // SAFETY: the CPU has AVX-512F and FMA (checked above).
        let a = s.spawn(|| unsafe { peak_avx512_fma() });
        // SAFETY: as for `a`.
        let b = s.spawn(|| unsafe { peak_avx512_fma() });
        a.join().expect("peak thread") + b.join().expect("peak thread")
    })
}

/// `count` inputs `x = u + sigma z` of `len` values each from noise stream `(seed, 0)`,
/// sigma log-uniform over [0.01, 10] (the schedule's range) and shared by the whole input.
fn noisy_inputs(seed: u64, count: usize, len: usize) -> Vec<(Vec<f32>, f32)> {
    let mut stream = NoiseStream::new(seed, 0);
    (0..count)
        .map(|_| {
            let sigma = (0.01f64.ln() + f64::from(stream.uniform()) * (10f64.ln() - 0.01f64.ln())).exp() as f32;
            let mut u = vec![0f32; len];
            let mut z = vec![0f32; len];
            stream.fill_uniform(&mut u);
            stream.fill_gaussian(&mut z);
            (u.iter().zip(&z).map(|(a, b)| a + sigma * b).collect(), sigma)
        })
        .collect()
}

/// One round of onnxruntime in a child (`ort_forward.py`, its start-up not timed): `reps`
/// calls at batch `batch` on `threads` intra-op threads; the mean ms per call and
/// onnxruntime's version.
fn ort_round(script: &Path, onnx: &Path, reps: usize, batch: usize, threads: usize) -> (f64, String) {
    let ort = json_of(Command::new(python()).arg(script).arg(onnx).args([
        NODES.to_string(),
        "1".to_owned(),
        reps.to_string(),
        batch.to_string(),
        threads.to_string(),
    ]));
    let ms = ort["round_ms"][0].as_f64().expect("round_ms");
    (ms, ort["onnxruntime"].as_str().unwrap_or("?").to_owned())
}

type Engine<'a> = (&'static str, Box<dyn FnMut(&[f32], f32) -> Vec<f32> + 'a>);
/// A batch engine: `(x [batch, 6, n], sigma)` to nothing (the output is kept inside).
type BatchEngine<'a> = (String, Box<dyn FnMut(&[f32], f32) + 'a>);

fn batch_section() -> Value {
    let dir = model_dir();
    let f32_file = read_aligned(&dir.join("ncsnv2-ngf8-n64-f32.trajw"));
    let v32 = WeightsView::from_bytes(f32_file.as_slice()).expect("f32 weights");
    let net = Ncsnv2::new(&v32).expect("f32 network");
    let onnx_path = dir.join("ncsnv2-ngf8-n64-f32.onnx");
    let run = load_run(&dir, Device::Cpu).expect("the run's checkpoint");
    let flops = Ncsnv2::dense_flops(8, NODES as u64) as f64;
    let max_batch = BATCHES.iter().copied().max().unwrap_or(1);
    // 4 inputs of the largest batch, x = u + sigma z with one sigma per call (a sampler's
    // batch shares its noise level).
    let inputs = noisy_inputs(5, 4, max_batch * 6 * NODES);
    let ort_script = repo().join("host-train/benches/ort_forward.py");
    let peak2 = two_core_peak_avx512();
    let mut packed_buf = vec![0f32; net.batch_weights_len()];
    let packed = net.pack_batch_weights(&mut packed_buf).expect("packed weights");
    let mut rows = Vec::new();
    for &threads in &THREADS {
        tch::set_num_threads(threads as i32);
        for &batch in &BATCHES {
            let len = batch * 6 * NODES;
            let reps = (400 / batch).max(2);
            let mut scratch: Vec<Vec<f32>> = (0..threads)
                .map(|_| vec![0f32; Ncsnv2::scratch_len(8, NODES)])
                .collect();
            let mut outs: Vec<Vec<f32>> = (0..threads).map(|_| vec![0f32; len]).collect();
            let net = &net;
            let model = &run.model;
            let isa = Isa::detect();
            let packed = &packed;
            // Groups of 16 samples, group g on thread g % threads.
            let mut lane_scratch: Vec<(Vec<Lanes>, Vec<f32>)> = (0..threads)
                .map(|_| (vec![Lanes::ZERO; batch::lanes_len(8, NODES)], vec![0f32; len]))
                .collect();
            let mut engines: Vec<BatchEngine<'_>> = vec![
                (
                    format!("traj-core batched (16 samples per pass, f32, {})", isa.name()),
                    Box::new(move |x: &[f32], s: f32| {
                        let group = LANES * 6 * NODES;
                        std::thread::scope(|sc| {
                            for (t, (lanes, out)) in lane_scratch.iter_mut().enumerate() {
                                sc.spawn(move || {
                                    let mut scratch = BatchScratch { lanes };
                                    for (g, xg) in x.chunks(group).enumerate().skip(t).step_by(threads) {
                                        let o = &mut out[g * group..g * group + xg.len()];
                                        net.forward_batch(isa, packed, xg, s, &mut scratch, o)
                                            .expect("batched forward");
                                    }
                                });
                            }
                        });
                    }),
                ),
                (
                    "traj-core per sample (f32, host fast path)".to_owned(),
                    Box::new(move |x: &[f32], s: f32| {
                        // Sample j on thread j % threads.
                        std::thread::scope(|sc| {
                            for (t, (scr, out)) in scratch.iter_mut().zip(outs.iter_mut()).enumerate() {
                                sc.spawn(move || {
                                    for j in (t..batch).step_by(threads) {
                                        let r = j * 6 * NODES..(j + 1) * 6 * NODES;
                                        net.forward(&x[r.clone()], s, scr, &mut out[r]).expect("forward");
                                    }
                                });
                            }
                        });
                    }),
                ),
                (
                    "tch (libtorch)".to_owned(),
                    Box::new(move |x: &[f32], s: f32| {
                        std::hint::black_box(tch_forward_f32(model, x, &vec![s; batch], batch, NODES).expect("tch"));
                    }),
                ),
            ];
            let mut rounds: Vec<Vec<f64>> = vec![Vec::new(); engines.len()];
            let mut ort_rounds = Vec::new();
            let mut ort_version = String::new();
            for r in 0..BATCH_ROUNDS {
                for (k, (_, f)) in engines.iter_mut().enumerate() {
                    let start = Instant::now();
                    for i in 0..reps {
                        let (x, s) = &inputs[(i + r) % inputs.len()];
                        f(std::hint::black_box(&x[..len]), *s);
                    }
                    rounds[k].push(1e3 * start.elapsed().as_secs_f64() / reps as f64);
                }
                let (ms, version) = ort_round(&ort_script, &onnx_path, reps, batch, threads);
                ort_rounds.push(ms);
                ort_version = version;
            }
            eprintln!("batch {batch}, {threads} thread(s) done");
            let ort_ms = median(&ort_rounds);
            let mut measured: Vec<(String, f64)> = engines
                .iter()
                .map(|(n, _)| n.clone())
                .zip(rounds.iter().map(|r| median(r)))
                .collect();
            measured.push((format!("onnxruntime {ort_version}"), ort_ms));
            for (name, ms) in measured {
                let per_sample = ms / batch as f64;
                let gflops = flops * batch as f64 / (ms * 1e-3) / 1e9;
                rows.push(json!({
                    "engine": name, "threads": threads, "batch": batch, "ms_per_call": ms,
                    "ms_per_sample": per_sample, "s_per_trajectory": per_sample * 1e-3 * FULL_EVALUATIONS,
                    "gflops": gflops, "two_core_peak_fraction": if peak2 > 0.0 { gflops / peak2 } else { 0.0 },
                    "ratio_to_onnxruntime": ms / ort_ms,
                }));
            }
        }
    }
    println!("\nscore evaluations in batches, ngf 8, 64 nodes, the shipped model, f32");
    println!(
        "two-core AVX-512 FMA peak (both cores running the FMA loop): {peak2:.1} GFLOP/s; median of {BATCH_ROUNDS} rounds\n"
    );
    println!(
        "| engine | threads | batch | ms per call | ms per sample | s per full sample (1,736 evaluations) | GFLOP/s | of the 2-core peak | time / onnxruntime |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for r in &rows {
        println!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.1} | {:.0} % | {:.2} |",
            r["engine"].as_str().unwrap_or("?"),
            r["threads"],
            r["batch"],
            r["ms_per_call"].as_f64().unwrap_or(0.0),
            r["ms_per_sample"].as_f64().unwrap_or(0.0),
            r["s_per_trajectory"].as_f64().unwrap_or(0.0),
            r["gflops"].as_f64().unwrap_or(0.0),
            100.0 * r["two_core_peak_fraction"].as_f64().unwrap_or(0.0),
            r["ratio_to_onnxruntime"].as_f64().unwrap_or(0.0)
        );
    }
    let sampler = whole_sampler(&v32, flops, peak2);
    json!({ "two_core_peak_gflops": peak2, "rounds": BATCH_ROUNDS, "table": rows, "sampler": sampler })
}

/// Whole samples on two threads, the shipped model's full schedule, as `traj sample` draws
/// them: the batched kernels for 32 and 100 trajectories, the exact path for 32.
fn whole_sampler(view: &WeightsView<'_>, flops: f64, peak2: f64) -> Value {
    use traj_host::sample::core_engine::{CoreSampler, Kernels, sample_core_with};
    let sampler = CoreSampler::Langevin(SamplerSettings::from_schedule(&view.header().schedule));
    let mut rows = Vec::new();
    println!("\nwhole samples, full schedule (1,736 evaluations), 2 threads, noise and Langevin updates included\n");
    println!("| kernels | trajectories | s | s per trajectory | GFLOP/s (network) | of the 2-core peak |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: |");
    for (kernels, count) in [(Kernels::Batched, 32), (Kernels::Batched, 100), (Kernels::Exact, 32)] {
        let drawn =
            sample_core_with(view, &sampler, None, None, 7, count, 2, kernels, &|_, _, _| {}).expect("sampling");
        let per = drawn.seconds / count as f64;
        let gflops = flops * FULL_EVALUATIONS / per / 1e9;
        let name = format!("{kernels:?} ({})", kernels.isa_name()).to_lowercase();
        println!(
            "| {name} | {count} | {:.1} | {per:.3} | {gflops:.1} | {:.0} % |",
            drawn.seconds,
            100.0 * gflops / peak2
        );
        rows.push(
            json!({ "kernels": name, "count": count, "seconds": drawn.seconds, "s_per_trajectory": per,
            "gflops": gflops, "two_core_peak_fraction": gflops / peak2 }),
        );
    }
    Value::Array(rows)
}

fn forward_section() -> Value {
    tch::set_num_threads(1);
    let dir = model_dir();
    let f32_file = read_aligned(&dir.join("ncsnv2-ngf8-n64-f32.trajw"));
    let f16_file = read_aligned(&dir.join("ncsnv2-ngf8-n64-f16.trajw"));
    let onnx_path = dir.join("ncsnv2-ngf8-n64-f32.onnx");
    let onnx = std::fs::read(&onnx_path).expect("the ONNX file");
    let v32 = WeightsView::from_bytes(f32_file.as_slice()).expect("f32 weights");
    let v16 = WeightsView::from_bytes(f16_file.as_slice()).expect("f16 weights");
    let net32 = Ncsnv2::new(&v32).expect("f32 network");
    let net16 = Ncsnv2::new(&v16).expect("f16 network");
    let tract = TractModel::load(&onnx, 1, NODES).expect("tract loads the ONNX");
    let run = load_run(&dir, Device::Cpu).expect("the run's checkpoint");
    let flops = Ncsnv2::dense_flops(8, NODES as u64);

    // 16 fixed inputs x = u + sigma z, sigma log-uniform over the schedule.
    let inputs = noisy_inputs(3, 16, 6 * NODES);

    let mut scratch32 = vec![0f32; Ncsnv2::scratch_len(8, NODES)];
    let mut scratch16 = scratch32.clone();
    let mut scratch_portable = scratch32.clone();
    let kernel = host_simd::active();
    let mut engines: Vec<Engine<'_>> = vec![
        (
            "traj-core f32",
            Box::new(|x: &[f32], s: f32| {
                let mut out = vec![0f32; 6 * NODES];
                net32.forward(x, s, &mut scratch32, &mut out).expect("forward");
                out
            }),
        ),
        (
            "traj-core f32, portable path (SSE2)",
            Box::new(|x: &[f32], s: f32| {
                let mut out = vec![0f32; 6 * NODES];
                host_simd::set_enabled(false);
                net32.forward(x, s, &mut scratch_portable, &mut out).expect("forward");
                host_simd::set_enabled(true);
                out
            }),
        ),
        (
            "traj-core f16",
            Box::new(|x: &[f32], s: f32| {
                let mut out = vec![0f32; 6 * NODES];
                net16.forward(x, s, &mut scratch16, &mut out).expect("forward");
                out
            }),
        ),
        (
            "tract-onnx",
            Box::new(|x: &[f32], s: f32| tract.run(x, &[s]).expect("tract")),
        ),
        (
            "tch (libtorch)",
            Box::new(|x: &[f32], s: f32| tch_forward_f32(&run.model, x, &[s], 1, NODES).expect("tch")),
        ),
    ];

    // Agreement first: every engine against traj-core f32 on each input.
    let reference: Vec<Vec<f32>> = inputs.iter().map(|(x, s)| (engines[0].1)(x, *s)).collect();
    let mut agreement = serde_json::Map::new();
    for (name, f) in engines.iter_mut() {
        let mut worst = 0f64;
        for ((x, s), want) in inputs.iter().zip(&reference) {
            let got = f(x, *s);
            let scale = want.iter().fold(0f64, |m, v| m.max(f64::from(*v).abs()));
            let d = want
                .iter()
                .zip(&got)
                .fold(0f64, |m, (a, b)| m.max(f64::from(a - b).abs()));
            worst = worst.max(d / scale);
        }
        eprintln!("{name}: max relative difference to traj-core f32 {worst:.2e}");
        agreement.insert((*name).to_owned(), json!(worst));
    }

    // Each round: every in-process engine, then onnxruntime in a child (one round of the
    // same calls; its start-up is not timed), so a load on the machine hits all alike.
    let ort_script = repo().join("host-train/benches/ort_forward.py");
    let mut rounds: Vec<Vec<f64>> = vec![Vec::new(); engines.len()];
    let mut ort_rounds = Vec::new();
    let mut ort_version = String::new();
    for r in 0..ROUNDS {
        for (k, (_, f)) in engines.iter_mut().enumerate() {
            let start = Instant::now();
            for i in 0..REPS {
                let (x, s) = &inputs[(i + r) % inputs.len()];
                std::hint::black_box(f(std::hint::black_box(x), *s));
            }
            rounds[k].push(1e3 * start.elapsed().as_secs_f64() / REPS as f64);
        }
        let (ms, version) = ort_round(&ort_script, &onnx_path, REPS, 1, 1);
        ort_rounds.push(ms);
        ort_version = version;
        eprintln!("round {} of {ROUNDS} done", r + 1);
    }
    let peaks = peaks_gflops();
    let peak = peaks.iter().map(|p| p.1).fold(0.0, f64::max);

    let mut rows: Vec<(String, f64)> = engines
        .iter()
        .zip(&rounds)
        .map(|((name, _), r)| ((*name).to_owned(), median(r)))
        .collect();
    let ort_ms = median(&ort_rounds);
    rows.push((format!("onnxruntime {ort_version}"), ort_ms));

    // One full sample each, with the model's own schedule from the header.
    let mut full = Vec::new();
    for (name, view, net) in [("f32", &v32, &net32), ("f16", &v16, &net16)] {
        let h = view.header();
        let settings = SamplerSettings::from_schedule(&h.schedule);
        let mut scratch = vec![0f32; langevin::scratch_len(8, NODES)];
        let mut image = vec![0f32; 6 * NODES];
        let start = Instant::now();
        let stats = langevin::sample(
            net,
            &h.schedule,
            &settings,
            &mut NoiseStream::new(7, 0),
            &mut scratch,
            &mut image,
        )
        .expect("full sample");
        full.push((name, stats.evaluations, start.elapsed().as_secs_f64()));
    }

    let features = if cfg!(target_feature = "avx512f") {
        "AVX-512 (-C target-cpu=native)"
    } else if cfg!(target_feature = "avx2") {
        "AVX2"
    } else {
        "portable x86-64 (SSE2)"
    };
    println!("\nforward pass, batch 1, one thread, ngf 8, 64 nodes; build: {features}; traj-core kernel: {kernel}");
    let peak_text: Vec<String> = peaks.iter().map(|(n, g)| format!("{n} {g:.1}")).collect();
    println!(
        "{flops} dense FLOP per forward; this core's f32 peaks (GFLOP/s): {}; \"of peak\" uses the highest",
        peak_text.join(", ")
    );
    println!("median of {ROUNDS} rounds x {REPS} calls\n");
    println!("| engine | ms per forward | GFLOP/s | of peak | time / onnxruntime |");
    println!("| --- | ---: | ---: | ---: | ---: |");
    let mut table = Vec::new();
    for (name, ms) in &rows {
        let gflops = flops as f64 / (ms * 1e-3) / 1e9;
        println!(
            "| {name} | {ms:.3} | {gflops:.1} | {:.0} % | {:.2} |",
            100.0 * gflops / peak,
            ms / ort_ms
        );
        table.push(json!({ "engine": name, "ms": ms, "gflops": gflops, "peak_fraction": gflops / peak, "ratio_to_onnxruntime": ms / ort_ms }));
    }
    println!();
    for (name, evals, s) in &full {
        println!(
            "one full 64-node sample, traj-core {name}: {evals} evaluations, {s:.2} s ({:.3} ms per evaluation)",
            1e3 * s / *evals as f64
        );
    }
    json!({
        "build": features, "kernel": kernel, "dense_flops": flops, "peak_gflops": peak,
        "peaks_gflops": peaks.iter().map(|(n, g)| json!({ "loop": n, "gflops": g })).collect::<Vec<_>>(), "rounds": ROUNDS, "reps": REPS,
        "table": table, "agreement_to_core_f32": agreement,
        "rounds_ms": rows.iter().map(|(n, _)| n.clone()).zip(rounds.iter().cloned().chain([ort_rounds])).collect::<Vec<_>>(),
        "full_sample": full.iter().map(|(n, e, s)| json!({ "dtype": n, "evaluations": e, "seconds": s })).collect::<Vec<_>>(),
    })
}

/// Test mode: traj-core (f32 file) against tract on the shipped ONNX, one input.
fn smoke() {
    let dir = model_dir();
    let file = read_aligned(&dir.join("ncsnv2-ngf8-n64-f32.trajw"));
    let view = WeightsView::from_bytes(file.as_slice()).expect("f32 weights");
    let net = Ncsnv2::new(&view).expect("network");
    let tract = TractModel::load(
        &std::fs::read(dir.join("ncsnv2-ngf8-n64-f32.onnx")).expect("ONNX"),
        1,
        NODES,
    )
    .expect("tract");
    let mut x = vec![0f32; 6 * NODES];
    NoiseStream::new(1, 0).fill_uniform(&mut x);
    let mut ours = vec![0f32; 6 * NODES];
    net.forward(&x, 0.3, &mut vec![0f32; Ncsnv2::scratch_len(8, NODES)], &mut ours)
        .expect("forward");
    let theirs = tract.run(&x, &[0.3]).expect("tract");
    let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs()));
    let d = ours.iter().zip(&theirs).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(d <= 1e-5 * scale, "traj-core and tract differ by {d} (scale {scale})");
    eprintln!(
        "peers (test mode, no timing): traj-core and tract agree to {:.1e}; run `cargo bench -p traj-host --bench peers` for the tables",
        d / scale
    );
}

fn traj() -> Command {
    Command::new(env!("CARGO_BIN_EXE_traj"))
}

fn train_section() -> Value {
    let tmp = std::env::temp_dir().join(format!("traj-bench-peers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let (ds, run, npy) = (tmp.join("dataset"), tmp.join("run"), tmp.join("samples.npy"));
    let p = |p: &Path| p.to_str().expect("utf-8 temp path").to_owned();
    json_of(traj().args([
        "dataset",
        "--nodes",
        "64",
        "--out",
        &p(&ds),
        "--no-plot",
        "--no-verify",
        "--json",
    ]));
    let steps = 60;
    let ours_train = json_of(traj().args([
        "train",
        "--dataset",
        &p(&ds),
        "--ngf",
        "8",
        "--nodes",
        "64",
        "--batch",
        "128",
        "--steps",
        &steps.to_string(),
        "--eval-every",
        "0",
        "--checkpoint-every",
        "1000",
        "--device",
        "cpu",
        "--threads",
        "2",
        "--quiet",
        "--out",
        &p(&run),
        "--json",
    ]));
    let ours_sample = json_of(traj().args([
        "sample",
        "--run",
        &p(&run),
        "--engine",
        "tch",
        "--count",
        "32",
        "--batch",
        "32",
        "--threads",
        "2",
        "--seed",
        "1",
        "--out",
        &p(&npy),
        "--json",
    ]));
    let script = repo().join("host-train/tests/pytorch_reference.py");
    let torch_train = json_of(Command::new(python()).arg(&script).args(["--bench", "8", "64"]));
    let torch_sample = json_of(
        Command::new(python())
            .arg(&script)
            .args(["--bench-sample", "8", "64", "32"]),
    );
    let _ = std::fs::remove_dir_all(&tmp);

    let num = |v: &Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"));
    let (a, b) = (
        num(&ours_train, "seconds_per_step"),
        num(&torch_train, "train_step_s_b128"),
    );
    let (c, d) = (
        num(&ours_sample, "seconds_per_trajectory"),
        num(&torch_sample, "seconds_per_trajectory"),
    );
    println!(
        "\ntraining and sampling, two threads, ngf 8, 64 nodes (PyTorch {})\n",
        torch_train["torch"].as_str().unwrap_or("?")
    );
    println!("| measure | traj (tch) | PyTorch | traj / PyTorch |");
    println!("| --- | ---: | ---: | ---: |");
    println!(
        "| training step, batch 128 (s; ours: mean over {steps} steps of `traj train`, PyTorch: best of 5 x 3) | {a:.3} | {b:.3} | {:.2} |",
        a / b
    );
    println!(
        "| sampling, batch 32, 1,301 evaluations (s per trajectory) | {c:.3} | {d:.3} | {:.2} |",
        c / d
    );
    json!({ "train_step_s": { "traj": a, "pytorch": b }, "sample_s_per_trajectory": { "traj": c, "pytorch": d },
            "traj_train": ours_train, "traj_sample": ours_sample, "pytorch_train": torch_train, "pytorch_sample": torch_sample })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // `cargo test --all-targets` runs bench targets too, without `--bench`: check only that
    // the shipped files load and the engines agree, and time nothing.
    if !args.iter().any(|a| a == "--bench") {
        smoke();
        return;
    }
    let section = args
        .iter()
        .find(|a| matches!(a.as_str(), "forward" | "batch" | "train" | "all"))
        .map_or("all", String::as_str);
    // Relative to the repository root (cargo runs benches in the package folder).
    let json_path = args
        .iter()
        .position(|a| a == "--json")
        .and_then(|i| args.get(i + 1))
        .map(|p| repo().join(p));
    let mut report = serde_json::Map::new();
    // Once per process, before any tch work (libtorch refuses a second call).
    tch::set_num_interop_threads(1);
    if matches!(section, "forward" | "all") {
        report.insert("forward".into(), forward_section());
    }
    if matches!(section, "batch" | "all") {
        report.insert("batch".into(), batch_section());
    }
    if matches!(section, "train" | "all") {
        report.insert("train".into(), train_section());
    }
    if let Some(path) = json_path {
        let text = serde_json::to_string_pretty(&Value::Object(report)).expect("JSON");
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        }
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        eprintln!("wrote {}", path.display());
    }
}
