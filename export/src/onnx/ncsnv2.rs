//! The NCSNv2 architecture as ONNX nodes: the stages of traj-core's one description
//! ([`traj_core::arch`]) walked in order, with the same layers, order and variable names as
//! the tch model in `host-train/src/model/{ncsnv2,layers,norm}.rs` (itself ermongroup/ncsnv2
//! `models/ncsnv2.py` for a `1 x 6 x n` input). Every choice that differs between blocks
//! (channels, resampling, dilation, the shortcut, the number of RCU units and CRP stages) and
//! the InstanceNorm++ epsilon come from `arch`; this file only spells the blocks as operators.
//!
//! The walk only needs the configuration: it records every weight it uses as a
//! [`TensorSpec`] (name and shape) and refers to it by name, so that the same walk both lists
//! the tensors a model needs ([`super::tensor_specs`]) and builds the graph
//! ([`super::ncsnv2_model`]), which then fills the initializers in from the caller's tensors.

use traj_core::arch::{self, BLOCKS_PER_STAGE, Dim, REFINE_STAGES, RES_STAGES, RefineStage, ResBlock, ResStage};

use super::TensorSpec;
use super::proto::{Attr, GraphBuilder};

/// Image rows: five data rows and a zero padding row (traj-core's one definition).
pub(crate) use traj_core::arch::ROWS;

/// The graph input holding the scaled image `[B, 1, 6, n]`.
pub(crate) const INPUT_X: &str = "x";
/// The graph input holding each sample's noise level `[B]`.
pub(crate) const INPUT_SIGMA: &str = "sigma";
/// The graph output, the score `[B, 1, 6, n]`.
pub(crate) const OUTPUT: &str = "score";

/// A value of the graph with its channel count and spatial size (the batch is symbolic).
#[derive(Clone)]
struct Value {
    name: String,
    c: usize,
    h: usize,
    w: usize,
}

/// The nodes of the network and the weights they use, in order of first use.
pub(crate) struct Walk {
    pub(crate) graph: GraphBuilder,
    pub(crate) specs: Vec<TensorSpec>,
}

/// Describes NCSNv2 with `ngf` filters for `nodes` columns. The caller has validated the
/// configuration (`ngf >= 2`, `nodes` even and small enough that no size overflows).
pub(crate) fn walk(ngf: usize, nodes: usize) -> Walk {
    let mut w = Walk {
        graph: GraphBuilder::default(),
        specs: Vec::new(),
    };
    let f = ngf;
    let x = Value {
        name: INPUT_X.to_owned(),
        c: 1,
        h: ROWS,
        w: nodes,
    };

    // h = 2x - 1, as `x * 2.0 - 1.0` in ncsnv2.rs.
    let two = w.graph.scalar_f32("const/two", 2.0);
    let one = w.graph.scalar_f32("const/one", 1.0);
    let scaled = w.graph.node("input", "Mul", &[&x.name, &two], vec![]);
    let h = w.graph.node("input", "Sub", &[&scaled, &one], vec![]);
    let h = Value { name: h, ..x };

    let ch = |d: Dim| d.channels(f).expect("the caller validated ngf");
    let mut h = w.conv(&h, arch::BEGIN_CONV, ch(arch::F1), 3, 1, true);
    // layer1 .. layer4, the skips of the refine blocks.
    let mut layers: Vec<Value> = Vec::with_capacity(RES_STAGES.len());
    for stage in &RES_STAGES {
        h = w.stage(&h, stage, f);
        layers.push(h.clone());
    }
    let mut previous: Option<Value> = None;
    for stage in &REFINE_STAGES {
        let xs: Vec<Value> = std::iter::once(layers[stage.skip].clone())
            .chain(previous.take())
            .collect();
        previous = Some(w.refine_block(&xs, stage, f));
    }
    let output = previous.expect("NCSNv2 has refine blocks");

    let normed = w.instance_norm_plus(&output, arch::NORMALIZER);
    let act = w.elu(&normed, arch::NORMALIZER);
    let out = w.conv(&act, arch::END_CONV, ch(arch::IMAGE), 3, 1, true);

    // score = out / sigma.view(B, 1, 1, 1).
    let shape = w.graph.vector_i64("const/shape_b111", &[-1, 1, 1, 1]);
    let sigma = w.graph.node("output", "Reshape", &[INPUT_SIGMA, &shape], vec![]);
    let score = w.graph.node("output", "Div", &[&out.name, &sigma], vec![]);
    // The graph output has a fixed name: rename the last node's output.
    let last = w.graph.nodes.last_mut().expect("the Div node was just added");
    debug_assert_eq!(last.output, [score]);
    last.output = vec![OUTPUT.to_owned()];
    w
}

impl Walk {
    /// Records a weight and returns its name.
    fn param(&mut self, name: String, shape: Vec<usize>) -> String {
        self.specs.push(TensorSpec {
            name: name.clone(),
            shape,
        });
        name
    }

    /// A stride-1 `k x k` convolution `x.c -> c_out` with "same" zero padding
    /// `dilation * (k / 2)`; weights `{scope}.weight` `[c_out, c_in, k, k]` and, with `bias`,
    /// `{scope}.bias` `[c_out]` (`Conv2d` in layers.rs).
    fn conv(&mut self, x: &Value, scope: &str, c_out: usize, k: usize, dilation: usize, bias: bool) -> Value {
        let weight = self.param(format!("{scope}.weight"), vec![c_out, x.c, k, k]);
        let mut inputs = vec![x.name.clone(), weight];
        if bias {
            inputs.push(self.param(format!("{scope}.bias"), vec![c_out]));
        }
        let (k, d) = (k as i64, dilation as i64);
        let pad = d * (k / 2);
        let refs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let name = self.graph.node(
            scope,
            "Conv",
            &refs,
            vec![
                ("kernel_shape", Attr::Ints(vec![k, k])),
                ("pads", Attr::Ints(vec![pad, pad, pad, pad])),
                ("dilations", Attr::Ints(vec![d, d])),
                ("strides", Attr::Ints(vec![1, 1])),
                ("group", Attr::Int(1)),
            ],
        );
        Value {
            name,
            c: c_out,
            ..x.clone()
        }
    }

    /// ELU with alpha 1 (`Tensor::elu`).
    fn elu(&mut self, x: &Value, scope: &str) -> Value {
        let name = self
            .graph
            .node(scope, "Elu", &[&x.name], vec![("alpha", Attr::Float(1.0))]);
        Value { name, ..x.clone() }
    }

    /// `a + b` (same shape).
    fn add(&mut self, a: &Value, b: &Value, scope: &str) -> Value {
        let name = self.graph.node(scope, "Add", &[&a.name, &b.name], vec![]);
        Value { name, ..a.clone() }
    }

    /// The mean of each 2 x 2 block (`avg_pool2d([2, 2], [2, 2])` of `ConvMeanPool`).
    fn mean_pool(&mut self, x: &Value, scope: &str) -> Value {
        let name = self.graph.node(
            scope,
            "AveragePool",
            &[&x.name],
            vec![
                ("kernel_shape", Attr::Ints(vec![2, 2])),
                ("strides", Attr::Ints(vec![2, 2])),
            ],
        );
        Value {
            name,
            h: x.h / 2,
            w: x.w / 2,
            ..x.clone()
        }
    }

    /// A per-channel parameter `[C]` as `[C, 1, 1]`, to broadcast against `[B, C, H, W]`.
    fn per_channel(&mut self, name: String, c: usize, scope: &str) -> String {
        let param = self.param(name, vec![c]);
        let shape = self.graph.vector_i64("const/shape_c11", &[-1, 1, 1]);
        self.graph.node(scope, "Reshape", &[&param, &shape], vec![])
    }

    /// InstanceNorm++ (`InstanceNorm2dPlus` in norm.rs) from primitive operators:
    ///
    /// ```text
    /// mu_c  = mean_hw(x_c)                         s2_c = mean_hw((x_c - mu_c)^2)  (biased)
    /// h_c   = (x_c - mu_c) / sqrt(s2_c + 1e-5)
    /// m_c   = (mu_c - mean_c(mu)) / sqrt(sum_c (mu_c - mean_c(mu))^2 / (C - 1) + 1e-5)
    /// out_c = (gamma_c h_c + beta_c) + (gamma_c alpha_c) m_c
    /// ```
    ///
    /// grouped as norm.rs computes it (`instance_norm(x; gamma, beta) + (gamma * alpha) * m`).
    fn instance_norm_plus(&mut self, x: &Value, scope: &str) -> Value {
        let c = x.c;
        let g = &mut self.graph;
        let eps = g.scalar_f32("const/norm_eps", arch::NORM_EPS_F32);
        let hw = || vec![("axes", Attr::Ints(vec![2, 3])), ("keepdims", Attr::Int(1))];

        // Per-channel spatial statistics, [B, C, 1, 1].
        let mu = g.node(scope, "ReduceMean", &[&x.name], hw());
        let d = g.node(scope, "Sub", &[&x.name, &mu], vec![]);
        let d2 = g.node(scope, "Mul", &[&d, &d], vec![]);
        let var = g.node(scope, "ReduceMean", &[&d2], hw());
        let var_eps = g.node(scope, "Add", &[&var, &eps], vec![]);
        let std = g.node(scope, "Sqrt", &[&var_eps], vec![]);
        let h = g.node(scope, "Div", &[&d, &std], vec![]);

        // The channel means standardised across channels, [B, C, 1, 1]; the variance is
        // unbiased (torch's `var_dim(.., unbiased = true)`): divide the sum by C - 1.
        let m = g.node(
            scope,
            "ReduceMean",
            &[&mu],
            vec![("axes", Attr::Ints(vec![1])), ("keepdims", Attr::Int(1))],
        );
        let dm = g.node(scope, "Sub", &[&mu, &m], vec![]);
        let dm2 = g.node(scope, "Mul", &[&dm, &dm], vec![]);
        // ReduceSum takes its axes as an input from opset 13 on.
        let axis1 = g.vector_i64("const/axis_1", &[1]);
        let ss = g.node(scope, "ReduceSum", &[&dm2, &axis1], vec![("keepdims", Attr::Int(1))]);
        let dof = g.scalar_f32(&format!("const/channels_minus_one_{c}"), (c - 1) as f32);
        let v = g.node(scope, "Div", &[&ss, &dof], vec![]);
        let v_eps = g.node(scope, "Add", &[&v, &eps], vec![]);
        let v_std = g.node(scope, "Sqrt", &[&v_eps], vec![]);
        let standardised = g.node(scope, "Div", &[&dm, &v_std], vec![]);

        let alpha = self.per_channel(format!("{scope}.alpha"), c, scope);
        let gamma = self.per_channel(format!("{scope}.gamma"), c, scope);
        let beta = self.per_channel(format!("{scope}.beta"), c, scope);
        let g = &mut self.graph;
        let scaled = g.node(scope, "Mul", &[&h, &gamma], vec![]);
        let shifted = g.node(scope, "Add", &[&scaled, &beta], vec![]);
        let ga = g.node(scope, "Mul", &[&gamma, &alpha], vec![]);
        let shift = g.node(scope, "Mul", &[&standardised, &ga], vec![]);
        let name = g.node(scope, "Add", &[&shifted, &shift], vec![]);
        Value { name, ..x.clone() }
    }

    /// A residual stage ([`ResStage`]): its blocks `{name}.0`, `{name}.1`, ...
    fn stage(&mut self, x: &Value, stage: &ResStage, f: usize) -> Value {
        let mut h = x.clone();
        for i in 0..BLOCKS_PER_STAGE {
            h = self.residual_block(&h, &format!("{}.{i}", stage.name), &stage.block(i), f);
        }
        h
    }

    /// `ResidualBlock` (layers.rs): `IN++ -> ELU -> conv1 -> IN++ -> ELU -> conv2`, plus the
    /// shortcut, with the layers [`ResBlock`]'s rules choose: conv1's width, `ConvMeanPool`
    /// (the convolution one scope deeper, then a 2 x 2 mean pool) when pooled, the shortcut's
    /// kernel, and the dilation of every 3 x 3 convolution.
    fn residual_block(&mut self, x: &Value, scope: &str, b: &ResBlock, f: usize) -> Value {
        let ch = |d: Dim| d.channels(f).expect("the caller validated ngf");
        let (mid, c_out) = (ch(b.mid()), ch(b.c_out));
        let d = usize::from(b.conv_dilation());
        let n1 = self.instance_norm_plus(x, &format!("{scope}.normalize1"));
        let a1 = self.elu(&n1, &format!("{scope}.normalize1"));
        let (conv1, conv2, shortcut) = (
            format!("{scope}.conv1"),
            format!("{scope}.conv2"),
            format!("{scope}.shortcut"),
        );
        let h = self.conv(&a1, &conv1, mid, 3, d, true);
        let h = self.post_conv1(&h, scope);
        let h = if b.pooled() {
            let h = self.conv(&h, &format!("{conv2}.conv"), c_out, 3, d, true);
            self.mean_pool(&h, &conv2)
        } else {
            self.conv(&h, &conv2, c_out, 3, d, true)
        };
        match b.shortcut_kernel() {
            None => self.add(x, &h, scope),
            Some(k) => {
                let k = usize::from(k);
                let s = if b.pooled() {
                    let s = self.conv(x, &format!("{shortcut}.conv"), c_out, k, d, true);
                    self.mean_pool(&s, &shortcut)
                } else {
                    self.conv(x, &shortcut, c_out, k, d, true)
                };
                self.add(&s, &h, scope)
            }
        }
    }

    /// `normalize2` then ELU, between the two convolutions of a residual block.
    fn post_conv1(&mut self, h: &Value, scope: &str) -> Value {
        let n2 = self.instance_norm_plus(h, &format!("{scope}.normalize2"));
        self.elu(&n2, &format!("{scope}.normalize2"))
    }

    /// `RCUBlock(features, n_blocks, RCU_CONVS)`: per block, [`arch::RCU_CONVS`] times `ELU ->
    /// 3 x 3 conv without bias` (`{scope}.{i}_{j}_conv`, 1-based), plus the block's input.
    fn rcu(&mut self, x: &Value, scope: &str, n_blocks: u8) -> Value {
        let mut x = x.clone();
        for i in 1..=n_blocks {
            let residual = x.clone();
            for j in 1..=arch::RCU_CONVS {
                let conv = format!("{scope}.{i}_{j}_conv");
                let a = self.elu(&x, &conv);
                x = self.conv(&a, &conv, residual.c, 3, 1, false);
            }
            x = self.add(&x, &residual, scope);
        }
        x
    }

    /// Bilinear resize with aligned corners (`upsample_bilinear2d(.., true, ..)`) to `h x w`.
    /// Given as scales rather than sizes, so that the batch dimension can stay symbolic; with
    /// `align_corners` the sampling positions depend only on the input and output lengths,
    /// and `floor(len * scale)` gives back the output length exactly for the integer ratios
    /// of this network (2 in both directions).
    fn resize(&mut self, x: &Value, scope: &str, h: usize, w: usize) -> Value {
        let (sh, sw) = (h as f32 / x.h as f32, w as f32 / x.w as f32);
        let scales = self
            .graph
            .vector_f32(&format!("const/scales_{sh}x{sw}"), &[1.0, 1.0, sh, sw]);
        let name = self.graph.node(
            scope,
            "Resize",
            &[&x.name, "", &scales],
            vec![
                ("mode", Attr::Str("linear")),
                ("coordinate_transformation_mode", Attr::Str("align_corners")),
            ],
        );
        Value {
            name,
            h,
            w,
            ..x.clone()
        }
    }

    /// `MSFBlock`: a 3 x 3 conv with bias per input (`{scope}.convs.{i}`), resized to `h x w`
    /// unless already that size, summed in input order.
    fn msf(&mut self, xs: &[Value], scope: &str, features: usize, h: usize, w: usize) -> Value {
        let mut sum: Option<Value> = None;
        for (i, x) in xs.iter().enumerate() {
            let conv = format!("{scope}.convs.{i}");
            let mut y = self.conv(x, &conv, features, 3, 1, true);
            if (y.h, y.w) != (h, w) {
                y = self.resize(&y, &conv, h, w);
            }
            sum = Some(match sum {
                Some(s) => self.add(&s, &y, scope),
                None => y,
            });
        }
        sum.expect("an MSF block has at least one input")
    }

    /// `CRPBlock(features, CRP_STAGES)`: ELU, then [`arch::CRP_STAGES`] times 5 x 5 max pool
    /// (stride 1, padding 2), 3 x 3 conv without bias (`{scope}.convs.{i}`), added to the
    /// running sum.
    fn crp(&mut self, x: &Value, scope: &str) -> Value {
        let mut x = self.elu(x, scope);
        let mut path = x.clone();
        for i in 0..arch::CRP_STAGES {
            let conv = format!("{scope}.convs.{i}");
            let pooled = self.graph.node(
                &conv,
                "MaxPool",
                &[&path.name],
                vec![
                    ("kernel_shape", Attr::Ints(vec![5, 5])),
                    ("strides", Attr::Ints(vec![1, 1])),
                    ("pads", Attr::Ints(vec![2, 2, 2, 2])),
                ],
            );
            let pooled = Value {
                name: pooled,
                ..path.clone()
            };
            path = self.conv(&pooled, &conv, x.c, 3, 1, false);
            x = self.add(&path, &x, scope);
        }
        x
    }

    /// `RefineBlock` of `stage` ([`RefineStage`]): an RCU of [`arch::ADAPT_RCU_UNITS`] units
    /// per input, MSF to the first input's size unless `start`, CRP, and the output RCU of
    /// `stage.output_rcu_units` units.
    fn refine_block(&mut self, xs: &[Value], stage: &RefineStage, f: usize) -> Value {
        let scope = stage.name;
        let features = stage.features.channels(f).expect("the caller validated ngf");
        let hs: Vec<Value> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| self.rcu(x, &format!("{scope}.adapt_convs.{i}"), arch::ADAPT_RCU_UNITS))
            .collect();
        let (h, w) = (xs[0].h, xs[0].w);
        let fused = if stage.start() {
            hs[0].clone()
        } else {
            self.msf(&hs, &format!("{scope}.msf"), features, h, w)
        };
        let pooled = self.crp(&fused, &format!("{scope}.crp"));
        self.rcu(&pooled, &format!("{scope}.output_convs"), stage.output_rcu_units)
    }
}
