//! The low-thrust family's network on traj-core: a 16-row image through the no_std network
//! equals the tch model's forward pass, and Langevin sampling by inpainting holds what a
//! request fixes and gives a solver start.

use tch::{Device, Kind, Tensor, nn};
use traj_core::langevin::{self, Known, SamplerSettings};
use traj_core::lowthrust::guess::{self, ROWS};
use traj_core::lowthrust::{Problem, Shooting, SolveOptions};
use traj_core::rng::NoiseStream;
use traj_core::weights::{Architecture, Family, Header, Range, Scaling, Schedule, WeightsView};
use traj_export::flat::{self, AlignedBytes, Dtype};
use traj_host::export::named_tensors;
use traj_host::model::{ModelConfig, Ncsnv2};

const NODES: i64 = 8;

fn header() -> Header {
    Header {
        architecture: Architecture::Ncsnv2,
        family: Family::LowThrust,
        ngf: 4,
        channels: 1,
        rows: ROWS as u32,
        nodes: NODES as u32,
        schedule: Schedule {
            sigma_max: 7.0,
            sigma_min: 0.01,
            levels: 12,
            steps_per_level: 2,
            eps: 1e-5,
            denoise: true,
        },
        scaling: Scaling {
            t_max_s: 4.32e7,
            ranges: [
                Range { min: 0.0, max: 4.32e7 },
                Range {
                    min: -2.8e8,
                    max: 2.4e8,
                },
                Range { min: -47.0, max: 44.0 },
                Range {
                    min: 600.0,
                    max: 1500.0,
                },
                Range { min: -1.2, max: 1.6 },
            ],
        },
        train_steps: 0,
        window: None,
    }
}

/// A randomly initialised tch model (norm parameters away from 1 and 0) and its flat file.
fn model() -> (nn::VarStore, Ncsnv2, AlignedBytes) {
    tch::manual_seed(11);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Ncsnv2::new(&vs.root(), &ModelConfig { ngf: 4, nodes: NODES });
    tch::no_grad(|| {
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
    let bytes = flat::write(&header(), &named_tensors(&vs).unwrap(), Dtype::F32).unwrap();
    (vs, net, AlignedBytes::copy_from(&bytes))
}

#[test]
fn a_sixteen_row_image_scores_as_in_tch() {
    let (_vs, tch_net, bytes) = model();
    let view = WeightsView::from_bytes(bytes.as_slice()).unwrap();
    assert_eq!(view.header().family, Family::LowThrust);
    let net = traj_core::nn::Ncsnv2::new(&view).unwrap();
    assert_eq!((net.rows(), net.nodes()), (ROWS, NODES as usize));
    let b = 3;
    let x = Tensor::rand([b, 1, ROWS as i64, NODES], (Kind::Float, Device::Cpu));
    let sigma = Tensor::from_slice(&[0.05f32, 0.5, 3.0]);
    let want = tch::no_grad(|| tch_net.forward(&x, &sigma));
    let xs: Vec<f32> = Vec::try_from(x.flatten(0, -1)).unwrap();
    let want: Vec<f32> = Vec::try_from(want.flatten(0, -1)).unwrap();
    let len = net.image_len();
    let mut scratch = vec![0.0f32; net.scratch_values()];
    let mut got = vec![0.0f32; xs.len()];
    for (i, s) in [0.05f32, 0.5, 3.0].into_iter().enumerate() {
        net.forward(
            &xs[i * len..(i + 1) * len],
            s,
            &mut scratch,
            &mut got[i * len..(i + 1) * len],
        )
        .unwrap();
    }
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let diff = want.iter().zip(&got).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        scale > 0.0 && diff / scale < 1e-5,
        "max |core - tch| / max |tch| = {}",
        diff / scale
    );
    // Sixteen rows need more scratch than the ballistic six of the same network.
    assert!(traj_core::nn::Ncsnv2::scratch_len(4, NODES as usize) < net.scratch_values());
}

#[test]
fn inpainted_sampling_holds_the_request_and_gives_a_unit_start() {
    let (_vs, _tch, bytes) = model();
    let view = WeightsView::from_bytes(bytes.as_slice()).unwrap();
    let net = traj_core::nn::Ncsnv2::new(&view).unwrap();
    let h = *view.header();
    let shooting = Shooting::new(&Problem::PYKEP_CASE_A, SolveOptions::default().tol).unwrap();
    let len = net.image_len();
    let (mut values, mut known) = (vec![0.0f32; len], vec![false; len]);
    guess::known_entries(&shooting, &h.scaling, &mut values, &mut known).unwrap();
    let settings = SamplerSettings::from_schedule(&h.schedule);
    let mut scratch = vec![0.0f32; langevin::guided_scratch_len_rows(net.ngf(), net.rows(), net.nodes())];
    let mut draw = |image: &mut [f32]| {
        let mut stream = NoiseStream::new(3, 0);
        langevin::sample_inpainted(
            &net,
            &h.schedule,
            &settings,
            Known::guided(&values, &known),
            &mut stream,
            &mut scratch,
            image,
        )
        .unwrap()
    };
    let mut image = vec![0.0f32; len];
    let stats = draw(&mut image);
    assert!(stats.evaluations > 0);
    for i in 0..len {
        assert!((0.0..=1.0).contains(&image[i]));
        if known[i] {
            assert_eq!(image[i], values[i], "entry {i}");
        }
    }
    let x = guess::start_from_image(&shooting, &h.scaling, &image).unwrap();
    assert!((x[..8].iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    // The same stream gives the same image.
    let mut again = vec![0.0f32; len];
    draw(&mut again);
    assert_eq!(image, again);
}
