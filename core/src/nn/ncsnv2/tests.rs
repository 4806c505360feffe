//! Tests of [`super`].

use super::*;
use crate::nn::kernels::conv::tests::naive;
use crate::nn::kernels::tests::Lcg;
use crate::nn::kernels::{instance_norm_plus, max_pool5x5, mean_pool2x2};
use crate::weights::layout::LAYOUT;
use std::collections::HashMap;
use std::string::String;
use std::vec;
use std::vec::Vec;

#[test]
fn dense_flops_of_the_default_network() {
    // Hand count for ngf 8, n 64: begin 3x3 1->8 at 384 px is 2*72*384 = 55,296 FLOP,
    // and the total is dominated by the 3x3 16->16 convolutions at 96 px.
    assert_eq!(Ncsnv2::dense_flops(8, 64), 29_073_408);
    // Convolution weights scale with ngf^2 (plus lower-order terms): ngf 16 is ~4x.
    let r = Ncsnv2::dense_flops(16, 64) as f64 / Ncsnv2::dense_flops(8, 64) as f64;
    assert!((3.8..4.0).contains(&r), "{r}");
}

/// Random weights for every tensor of the layout at `ngf`, scaled like PyTorch's init
/// (convolutions U(-1/sqrt(fan_in), ..), IN++ alpha and gamma near 1, beta small).
pub(crate) fn random_weights(ngf: u32, seed: u64) -> HashMap<String, (Vec<u32>, Vec<f32>)> {
    let mut r = Lcg(seed);
    LAYOUT
        .iter()
        .map(|e| {
            let shape = e.shape(ngf).unwrap();
            let dims = shape.dims().to_vec();
            let numel = shape.numel().unwrap() as usize;
            let name = String::from(e.name());
            let values: Vec<f32> = if name.ends_with(".alpha") || name.ends_with(".gamma") {
                (0..numel).map(|_| 1.0 + 0.05 * r.next()).collect()
            } else if name.ends_with(".beta") {
                (0..numel).map(|_| 0.05 * r.next()).collect()
            } else {
                let fan_in: u32 = if dims.len() == 4 {
                    dims[1..].iter().product()
                } else {
                    dims[0]
                };
                let bound = 1.0 / (fan_in as f32).sqrt();
                (0..numel).map(|_| bound * r.next()).collect()
            };
            (name, (dims, values))
        })
        .collect()
}

pub(crate) fn net<'a>(ngf: usize, nodes: usize, w: &'a HashMap<String, (Vec<u32>, Vec<f32>)>) -> Ncsnv2<'a> {
    Ncsnv2::from_tensors(ngf, nodes, |name| {
        w.get(name).map(|(dims, v)| Tensor {
            shape: crate::weights::Shape::new(dims).unwrap(),
            data: TensorData::F32(v),
        })
    })
    .unwrap()
}

/// The tch model's forward in plain, unfused steps on Vecs: the naive convolution, the
/// separate pooling, upsampling, norm and ELU kernels, one fresh tensor per step.
struct Reference<'w> {
    w: &'w HashMap<String, (Vec<u32>, Vec<f32>)>,
}

impl Reference<'_> {
    fn t(&self, name: &str) -> &[f32] {
        &self.w[name].1
    }
    fn conv(&self, x: &[f32], s: Shape, p: &str, taps: Taps, bias: bool) -> (Vec<f32>, Shape) {
        let (dims, wt) = &self.w[&format!("{p}.weight")];
        let c_out = dims[0] as usize;
        let b = bias.then(|| self.t(&format!("{p}.bias")));
        (naive(x, s, taps, wt, b, c_out), Shape::new(c_out, s.h, s.w))
    }
    fn norm(&self, x: &[f32], s: Shape, p: &str) -> Vec<f32> {
        let mut coeffs = vec![0.0; 2 * s.c];
        let mut out = vec![0.0; x.len()];
        let (a, g, b) = (
            self.t(&format!("{p}.alpha")),
            self.t(&format!("{p}.gamma")),
            self.t(&format!("{p}.beta")),
        );
        instance_norm_plus(x, s, a, g, b, &mut coeffs, &mut out).unwrap();
        out
    }
    fn elu(x: &[f32]) -> Vec<f32> {
        x.iter().map(|&v| crate::nn::kernels::elu(v)).collect()
    }
    fn add(a: &[f32], b: &[f32]) -> Vec<f32> {
        a.iter().zip(b).map(|(x, y)| x + y).collect()
    }
    fn pool(x: &[f32], s: Shape) -> (Vec<f32>, Shape) {
        let mut out = vec![0.0; x.len() / 4];
        mean_pool2x2(x, s, &mut out).unwrap();
        (out, Shape::new(s.c, s.h / 2, s.w / 2))
    }
    /// kind: 0 plain, 1 down with pooling, 2 down dilated.
    fn res(&self, x: &[f32], s: Shape, p: &str, kind: u8, d: usize) -> (Vec<f32>, Shape) {
        let taps = Taps::Three { dilation: d };
        let h = Self::elu(&self.norm(x, s, &format!("{p}.normalize1")));
        let (h, hs) = self.conv(&h, s, &format!("{p}.conv1"), taps, true);
        let h2 = Self::elu(&self.norm(&h, hs, &format!("{p}.normalize2")));
        match kind {
            0 => {
                let (h, _) = self.conv(&h2, hs, &format!("{p}.conv2"), taps, true);
                (Self::add(x, &h), s)
            }
            1 => {
                let (h, os) = self.conv(&h2, hs, &format!("{p}.conv2.conv"), taps, true);
                let (h, ps) = Self::pool(&h, os);
                let (sc, ss) = self.conv(x, s, &format!("{p}.shortcut.conv"), Taps::One, true);
                let (sc, _) = Self::pool(&sc, ss);
                (Self::add(&sc, &h), ps)
            }
            _ => {
                let (h, os) = self.conv(&h2, hs, &format!("{p}.conv2"), taps, true);
                let (sc, _) = self.conv(x, s, &format!("{p}.shortcut"), taps, true);
                (Self::add(&sc, &h), os)
            }
        }
    }
    fn rcu(&self, x: &[f32], s: Shape, p: &str, blocks: usize) -> Vec<f32> {
        let mut x = x.to_vec();
        let t1 = Taps::Three { dilation: 1 };
        for b in 1..=blocks {
            let residual = x.clone();
            for st in 1..=2 {
                x = self.conv(&Self::elu(&x), s, &format!("{p}.{b}_{st}_conv"), t1, false).0;
            }
            x = Self::add(&x, &residual);
        }
        x
    }
    fn refine(&self, xs: &[(&[f32], Shape)], out: Shape, p: &str, end: bool) -> Vec<f32> {
        let t1 = Taps::Three { dilation: 1 };
        let hs: Vec<(Vec<f32>, Shape)> = xs
            .iter()
            .enumerate()
            .map(|(i, (x, s))| (self.rcu(x, *s, &format!("{p}.adapt_convs.{i}"), 2), *s))
            .collect();
        let mut h = if hs.len() == 1 {
            hs[0].0.clone()
        } else {
            let mut sum: Option<Vec<f32>> = None;
            for (i, (x, s)) in hs.iter().enumerate() {
                let (c, cs) = self.conv(x, *s, &format!("{p}.msf.convs.{i}"), t1, true);
                let c = if (cs.h, cs.w) == (out.h, out.w) {
                    c
                } else {
                    let mut u = vec![0.0; cs.c * out.h * out.w];
                    upsample_bilinear(&c, cs, out.h, out.w, Store::Write, &mut u).unwrap();
                    u
                };
                sum = Some(match sum {
                    Some(s) => Self::add(&s, &c),
                    None => c,
                });
            }
            sum.unwrap()
        };
        // CRP.
        h = Self::elu(&h);
        let mut path = h.clone();
        for i in 0..2 {
            let mut pooled = vec![0.0; path.len()];
            let mut row = vec![0.0; out.w];
            max_pool5x5(&path, out, &mut row, &mut pooled).unwrap();
            path = self.conv(&pooled, out, &format!("{p}.crp.convs.{i}"), t1, false).0;
            h = Self::add(&path, &h);
        }
        self.rcu(&h, out, &format!("{p}.output_convs"), if end { 3 } else { 1 })
    }
    fn forward(&self, f: usize, n: usize, x: &[f32], sigma: f32) -> Vec<f32> {
        let t1 = Taps::Three { dilation: 1 };
        let h: Vec<f32> = x.iter().map(|&v| v * 2.0 - 1.0).collect();
        let (h, s) = self.conv(&h, Shape::new(1, 6, n), "begin_conv", t1, true);
        let (h, s) = self.res(&h, s, "res1.0", 0, 1);
        let (l1, s1) = self.res(&h, s, "res1.1", 0, 1);
        let (h, s) = self.res(&l1, s1, "res2.0", 1, 1);
        let (l2, s2) = self.res(&h, s, "res2.1", 0, 1);
        let (h, s) = self.res(&l2, s2, "res3.0", 2, 2);
        let (l3, s3) = self.res(&h, s, "res3.1", 0, 2);
        let (h, s) = self.res(&l3, s3, "res4.0", 2, 4);
        let (l4, s4) = self.res(&h, s, "res4.1", 0, 4);
        let half = Shape::new(2 * f, 3, n / 2);
        let r1 = self.refine(&[(&l4, s4)], half, "refine1", false);
        let r2 = self.refine(&[(&l3, s3), (&r1, half)], half, "refine2", false);
        let q = Shape::new(f, 3, n / 2);
        let r3 = self.refine(&[(&l2, s2), (&r2, half)], q, "refine3", false);
        let full = Shape::new(f, 6, n);
        let r4 = self.refine(&[(&l1, s1), (&r3, q)], full, "refine4", true);
        let h = Self::elu(&self.norm(&r4, full, "normalizer"));
        let (o, _) = self.conv(&h, full, "end_conv", t1, true);
        o.iter().map(|v| v / sigma).collect()
    }
}

fn input(n: usize, seed: u64) -> Vec<f32> {
    let mut r = Lcg(seed);
    (0..6 * n).map(|_| 0.5 + 0.6 * r.next()).collect()
}

#[test]
fn forward_equals_the_unfused_reference_bit_for_bit() {
    for (ngf, nodes, seed) in [(8usize, 64usize, 1u64), (2, 8, 2), (3, 2, 3), (5, 18, 4), (4, 40, 5)] {
        let w = random_weights(ngf as u32, seed);
        let net = net(ngf, nodes, &w);
        let x = input(nodes, seed + 100);
        let sigma = 0.37;
        let mut scratch = vec![f32::NAN; Ncsnv2::scratch_len(ngf, nodes)];
        let mut out = vec![0.0; 6 * nodes];
        net.forward(&x, sigma, &mut scratch, &mut out).unwrap();
        let want = Reference { w: &w }.forward(ngf, nodes, &x, sigma);
        let max = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(max > 0.1, "a degenerate output ({max}) would prove little");
        assert_eq!(out, want, "ngf {ngf}, nodes {nodes}");
    }
}

#[test]
fn scratch_len_is_exact_and_its_contents_do_not_matter() {
    assert_eq!(Ncsnv2::scratch_len(8, 64), 13_056);
    let (ngf, nodes) = (4, 16);
    let w = random_weights(ngf as u32, 9);
    let net = net(ngf, nodes, &w);
    let x = input(nodes, 10);
    let len = Ncsnv2::scratch_len(ngf, nodes);
    let mut out_a = vec![0.0; 6 * nodes];
    let mut scratch = vec![0.0; len + 7];
    net.forward(&x, 1.0, &mut scratch, &mut out_a).unwrap();
    let mut out_b = vec![0.0; 6 * nodes];
    let mut scratch = vec![f32::NAN; len];
    net.forward(&x, 1.0, &mut scratch, &mut out_b).unwrap();
    assert_eq!(out_a, out_b);
    let mut scratch = vec![0.0; len - 1];
    assert_eq!(
        net.forward(&x, 1.0, &mut scratch, &mut out_b),
        Err(NnError::ScratchTooSmall {
            needed: len,
            got: len - 1
        })
    );
    // Dividing by sigma is the last step.
    let mut out_c = vec![0.0; 6 * nodes];
    let mut scratch = vec![0.0; len];
    net.forward(&x, 0.25, &mut scratch, &mut out_c).unwrap();
    for (a, c) in out_a.iter().zip(&out_c) {
        assert_eq!(*c, *a / 0.25);
    }
}

#[test]
fn f16_weights_equal_f32_weights_of_the_same_values() {
    let (ngf, nodes) = (4, 16);
    let w32 = random_weights(ngf as u32, 11);
    let rounded: HashMap<String, (Vec<u32>, Vec<f32>)> = w32
        .iter()
        .map(|(k, (d, v))| {
            (
                k.clone(),
                (d.clone(), v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect()),
            )
        })
        .collect();
    let halves: HashMap<String, (Vec<u32>, Vec<half::f16>)> = w32
        .iter()
        .map(|(k, (d, v))| {
            (
                k.clone(),
                (d.clone(), v.iter().map(|&x| half::f16::from_f32(x)).collect()),
            )
        })
        .collect();
    let net16 = Ncsnv2::from_tensors(ngf, nodes, |name| {
        halves.get(name).map(|(dims, v)| Tensor {
            shape: crate::weights::Shape::new(dims).unwrap(),
            data: TensorData::F16(v),
        })
    })
    .unwrap();
    let net32 = net(ngf, nodes, &rounded);
    let x = input(nodes, 12);
    let mut scratch = vec![0.0; Ncsnv2::scratch_len(ngf, nodes)];
    let (mut a, mut b) = (vec![0.0; 6 * nodes], vec![0.0; 6 * nodes]);
    net16.forward(&x, 0.1, &mut scratch, &mut a).unwrap();
    net32.forward(&x, 0.1, &mut scratch, &mut b).unwrap();
    assert_eq!(a, b);
}

#[test]
fn new_reads_the_header_and_refuses_a_one_filter_network() {
    // The weights module's committed test file: a valid flat file for ngf 1, 4 nodes. With
    // one filter InstanceNorm++ has no cross-channel variance (0 / 0), so it is refused.
    let bytes = crate::include_weights!("../../weights/testdata/ngf1-n4-f16.trajw");
    let view = crate::weights::WeightsView::from_bytes(bytes).unwrap();
    assert_eq!(
        Ncsnv2::new(&view).err(),
        Some(NnError::UnsupportedNetwork { ngf: 1, nodes: 4 })
    );
}

#[test]
fn bad_weights_and_arguments_are_errors() {
    let (ngf, nodes) = (2, 8);
    let w = random_weights(ngf as u32, 13);
    let lookup = |skip: &'static str, bad_shape: &'static str| {
        let w = &w;
        move |name: &str| {
            if name == skip {
                return None;
            }
            w.get(name).map(|(dims, v)| {
                let dims: Vec<u32> = if name == bad_shape {
                    vec![dims.iter().product()]
                } else {
                    dims.clone()
                };
                Tensor {
                    shape: crate::weights::Shape::new(&dims).unwrap(),
                    data: TensorData::F32(v),
                }
            })
        }
    };
    assert_eq!(
        Ncsnv2::from_tensors(ngf, nodes, lookup("refine3.msf.convs.1.bias", "")).err(),
        Some(NnError::MissingTensor {
            name: "refine3.msf.convs.1.bias"
        })
    );
    assert_eq!(
        Ncsnv2::from_tensors(ngf, nodes, lookup("", "res4.0.shortcut.weight")).err(),
        Some(NnError::TensorShape {
            name: "res4.0.shortcut.weight"
        })
    );
    // Weights of another ngf do not fit.
    assert!(matches!(
        Ncsnv2::from_tensors(3, nodes, lookup("", "")).err(),
        Some(NnError::TensorShape { .. })
    ));
    for (f, n) in [(1, 8), (2, 7), (2, 0), (usize::MAX / 4, 8)] {
        assert_eq!(
            Ncsnv2::from_tensors(f, n, lookup("", "")).err(),
            Some(NnError::UnsupportedNetwork { ngf: f, nodes: n })
        );
    }
    assert_eq!(Ncsnv2::scratch_len(usize::MAX / 4, 8), usize::MAX);

    let net = Ncsnv2::from_tensors(ngf, nodes, lookup("", "")).unwrap();
    let mut scratch = vec![0.0; Ncsnv2::scratch_len(ngf, nodes)];
    let x = input(nodes, 14);
    let mut out = vec![0.0; 6 * nodes];
    for sigma in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert_eq!(net.forward(&x, sigma, &mut scratch, &mut out), Err(NnError::BadSigma));
    }
    assert!(matches!(
        net.forward(&x[1..], 1.0, &mut scratch, &mut out),
        Err(NnError::Length {
            what: "network input",
            ..
        })
    ));
    assert!(matches!(
        net.forward(&x, 1.0, &mut scratch, &mut out[1..]),
        Err(NnError::Length {
            what: "network output",
            ..
        })
    ));
}
