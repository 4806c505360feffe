//! Where the time of two host jobs goes, printed as tables: what the peer benchmarks
//! (`benches/peers.rs`, which compare whole jobs with PyTorch, onnxruntime and tract) do not
//! break down.
//!
//! `cargo bench -p traj-host --bench parts [-- train|npy]`
//!
//! **train**: one `traj train` optimiser step at ngf 8, batch 128, 64 nodes, 2 torch threads
//! on the CPU, split into the DSM loss's forward pass, the backward pass, the Adam update and
//! the EMA update (traj-host's own `train::{dsm_loss, adam, ema}`); the mean of 10 steps after
//! 2 warm-up steps.
//!
//! **npy**: writing and reading a dataset-sized `.npy` file (26,019 x 5 x 1,024 f64, the
//! 1,024-node dataset, 1.07 GB) in the system temp folder, with `traj_host::npy` and, side
//! by side, with the `npyz` crate (its builder writer through a `BufWriter`, followed by an
//! fsync like ours; its `NpyFile::into_vec` reader through a `BufReader`). It also reports
//! where each writer puts the data (numpy 1.23+ aligns them to 64 bytes) and whether each
//! reader reads the other's file. Needs 2.2 GB of free disk.

use std::time::Instant;

use tch::{Device, Kind, Tensor, nn};
use traj_host::model::{ModelConfig, Ncsnv2};
use traj_host::npy::{read_f64, write_f64};
use traj_host::train::{adam::Adam, dsm_loss, ema::Ema, sorted_variables};

fn train_step() {
    tch::set_num_threads(2);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = Ncsnv2::new(&vs.root(), &ModelConfig { ngf: 8, nodes: 64 });
    let evs = nn::VarStore::new(Device::Cpu);
    let _ema_model = Ncsnv2::new(&evs.root(), &ModelConfig { ngf: 8, nodes: 64 });
    let (_, params) = sorted_variables(&vs);
    let (_, shadow) = sorted_variables(&evs);
    let mut adam = Adam::new(params.iter().map(Tensor::shallow_clone).collect(), 0.9, 0.999, 1e-8);
    let mut ema = Ema::new(shadow, &params, 0.999);
    let x = Tensor::rand([128, 1, 6, 64], (Kind::Float, Device::Cpu));
    let z = Tensor::randn([128, 1, 6, 64], (Kind::Float, Device::Cpu));
    let sig = Tensor::rand([128], (Kind::Float, Device::Cpu)) * 5.0 + 0.01;
    let (mut tf, mut tb, mut ta, mut te) = (0.0, 0.0, 0.0, 0.0);
    let n = 10;
    for i in 0..n + 2 {
        let t0 = Instant::now();
        let loss = dsm_loss(&model, &x, &z, &sig);
        let t1 = Instant::now();
        let grads = Tensor::run_backward(&[&loss], &params, false, false);
        let t2 = Instant::now();
        adam.step(&grads, 1e-4);
        let t3 = Instant::now();
        ema.update(&params);
        let t4 = Instant::now();
        if i >= 2 {
            tf += (t1 - t0).as_secs_f64();
            tb += (t2 - t1).as_secs_f64();
            ta += (t3 - t2).as_secs_f64();
            te += (t4 - t3).as_secs_f64();
        }
    }
    let k = f64::from(n);
    let step = (tf + tb + ta + te) / k;
    println!("## train: one optimiser step, ngf 8, batch 128, 64 nodes, 2 threads (mean of {n})\n");
    println!("| part | s | share |\n| --- | ---: | ---: |");
    for (part, t) in [("forward (DSM loss)", tf), ("backward", tb), ("Adam", ta), ("EMA", te)] {
        println!("| {part} | {:.4} | {:.1} % |", t / k, 100.0 * t / k / step);
    }
    println!("| step | {step:.4} | 100 % |\n");
}

fn npy_dataset_size() {
    use npyz::WriterBuilder;
    use std::io::{BufReader, BufWriter};
    let dir = tempfile::Builder::new()
        .prefix("traj-bench-npy-")
        .tempdir()
        .expect("a scratch folder in the system temp folder");
    let shape = [26019, 5, 1024];
    let values: Vec<f64> = (0..shape.iter().product::<usize>()).map(|i| i as f64 * 0.5).collect();
    let ours = dir.path().join("ours.npy");
    let theirs = dir.path().join("npyz.npy");

    let t = Instant::now();
    write_f64(&ours, &shape, &values).expect("write");
    let w_ours = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let back = read_f64(&ours).expect("read");
    let r_ours = t.elapsed().as_secs_f64();
    assert!(back.data == values, "the file reads back as written");
    drop(back);

    let t = Instant::now();
    {
        let file = std::fs::File::create(&theirs).expect("create");
        let shape_u64: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&shape_u64)
            .writer(BufWriter::new(file))
            .begin_nd()
            .expect("npyz header");
        w.extend(values.iter().copied()).expect("npyz write");
        w.finish().expect("npyz finish");
        std::fs::File::open(&theirs).and_then(|f| f.sync_all()).expect("fsync");
    }
    let w_npyz = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let file = std::fs::File::open(&theirs).expect("open");
    let back: Vec<f64> = npyz::NpyFile::new(BufReader::new(file))
        .expect("npyz header")
        .into_vec()
        .expect("npyz read");
    let r_npyz = t.elapsed().as_secs_f64();
    assert!(back == values, "npyz reads back its own file");
    drop(back);

    // Where the data start (the header length), and whether each reads the other's file.
    let data_offset = |path: &std::path::Path| {
        let bytes = std::fs::metadata(path).expect("stat").len();
        bytes - (values.len() * 8) as u64
    };
    let npyz_reads_ours = npyz::NpyFile::new(BufReader::new(std::fs::File::open(&ours).expect("open")))
        .and_then(|f| f.into_vec::<f64>())
        .is_ok_and(|v| v == values);
    let ours_reads_npyz = read_f64(&theirs).is_ok_and(|a| a.data == values);
    let mb = (values.len() * 8) as f64 / 1e6;
    println!("## npy: 26,019 x 5 x 1,024 f64 ({mb:.0} MB)\n");
    println!("| operation | traj_host::npy s | MB/s | npyz s | MB/s | npyz / ours |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: |");
    println!(
        "| write (with fsync) | {w_ours:.2} | {:.0} | {w_npyz:.2} | {:.0} | {:.2} |",
        mb / w_ours,
        mb / w_npyz,
        w_npyz / w_ours
    );
    println!(
        "| read | {r_ours:.2} | {:.0} | {r_npyz:.2} | {:.0} | {:.2} |\n",
        mb / r_ours,
        mb / r_npyz,
        r_npyz / r_ours
    );
    println!(
        "data offset (header bytes): traj_host::npy {}, npyz {}; npyz reads ours: {npyz_reads_ours}; ours reads npyz's: {ours_reads_npyz}\n",
        data_offset(&ours),
        data_offset(&theirs)
    );
}

fn main() {
    // `cargo bench` passes `--bench`; the other words pick the sections.
    let picked: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let wants = |s: &str| picked.is_empty() || picked.iter().any(|p| p == s);
    if wants("train") {
        train_step();
    }
    if wants("npy") {
        npy_dataset_size();
    }
}
