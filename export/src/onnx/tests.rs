//! Unit tests of the ONNX writer without libtorch: the weight list, the model's metadata,
//! tract loading and running the graph, and every typed error. The comparison with the tch
//! forward pass (and onnxruntime) is `host-train/tests/onnx_export.rs`.

use super::*;
use prost::Message;

/// A small deterministic generator (xorshift64*), so that the tests need no `rand`.
struct Rng(u64);

impl Rng {
    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (v >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }
}

/// Weights drawn like the tch initialisation (convolutions U(+-1/sqrt(fan_in)); IN++
/// alpha and gamma near 1, beta near 0, but not at their init so that all three matter).
fn random_tensors(config: OnnxConfig, seed: u64) -> Vec<NamedTensor> {
    let mut rng = Rng(seed | 1);
    tensor_specs(config)
        .unwrap()
        .into_iter()
        .map(|spec| {
            let n: usize = spec.shape.iter().product();
            let data = if spec.name.ends_with(".alpha") || spec.name.ends_with(".gamma") {
                (0..n).map(|_| rng.range(0.7, 1.3)).collect()
            } else if spec.name.ends_with(".beta") {
                (0..n).map(|_| rng.range(-0.3, 0.3)).collect()
            } else {
                let fan_in: usize = if spec.shape.len() == 4 {
                    spec.shape[1..].iter().product()
                } else {
                    // A bias: the fan-in of its convolution is unknown here; any small range.
                    9
                };
                let bound = 1.0 / (fan_in as f32).sqrt();
                (0..n).map(|_| rng.range(-bound, bound)).collect()
            };
            NamedTensor {
                name: spec.name,
                shape: spec.shape,
                data,
            }
        })
        .collect()
}

fn inputs(batch: usize, nodes: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng(seed | 1);
    let x = (0..batch * ROWS * nodes).map(|_| rng.uniform()).collect();
    let sigma = (0..batch).map(|_| rng.range(0.01, 10.0)).collect();
    (x, sigma)
}

fn model_bytes(config: OnnxConfig, seed: u64) -> Vec<u8> {
    write(&ncsnv2_model(config, &random_tensors(config, seed)).unwrap()).unwrap()
}

#[test]
fn weight_list_has_the_reference_parameter_count_and_unique_names() {
    for f in [2usize, 3, 8, 16, 64] {
        let specs = tensor_specs(OnnxConfig::new(f, 64)).unwrap();
        assert_eq!(specs.len(), 153, "ngf {f}");
        let total: usize = specs.iter().map(|s| s.shape.iter().product::<usize>()).sum();
        assert_eq!(total, 1811 * f * f + 141 * f + 1, "ngf {f}");
        let names: HashSet<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names.len(), specs.len(), "duplicate names for ngf {f}");
    }
    // The parameter count does not depend on the column count.
    let a = tensor_specs(OnnxConfig::new(8, 2)).unwrap();
    let b = tensor_specs(OnnxConfig::new(8, 1024)).unwrap();
    assert_eq!(a, b);
}

#[test]
fn weight_names_and_shapes_follow_the_state_dict() {
    let specs = tensor_specs(OnnxConfig::new(8, 64)).unwrap();
    let shape = |name: &str| -> Option<Vec<usize>> { specs.iter().find(|s| s.name == name).map(|s| s.shape.clone()) };
    let cases: [(&str, &[usize]); 12] = [
        ("begin_conv.weight", &[8, 1, 3, 3]),
        ("begin_conv.bias", &[8]),
        ("res1.0.normalize1.alpha", &[8]),
        // The 'down' block: ConvMeanPool convolutions sit under `.conv`.
        ("res2.0.conv1.weight", &[8, 8, 3, 3]),
        ("res2.0.normalize2.gamma", &[8]),
        ("res2.0.conv2.conv.weight", &[16, 8, 3, 3]),
        ("res2.0.shortcut.conv.weight", &[16, 8, 1, 1]),
        // The dilated 'down' block keeps 2f channels but still has a 3 x 3 shortcut.
        ("res3.0.shortcut.weight", &[16, 16, 3, 3]),
        ("refine1.adapt_convs.0.2_2_conv.weight", &[16, 16, 3, 3]),
        ("refine3.msf.convs.1.weight", &[8, 16, 3, 3]),
        ("refine4.output_convs.3_2_conv.weight", &[8, 8, 3, 3]),
        ("end_conv.weight", &[1, 8, 3, 3]),
    ];
    for (name, want) in cases {
        assert_eq!(shape(name).as_deref(), Some(want), "{name}");
    }
    // No MSF in the start block, no shortcut where the identity serves, no bias in RCU / CRP.
    for absent in [
        "refine1.msf.convs.0.weight",
        "res1.0.shortcut.weight",
        "res2.1.shortcut.weight",
        "refine1.crp.convs.0.bias",
        "refine1.adapt_convs.0.1_1_conv.bias",
    ] {
        assert_eq!(shape(absent), None, "{absent}");
    }
}

#[test]
fn model_carries_opset_inputs_outputs_and_metadata() {
    let config = OnnxConfig::new(2, 8);
    let model = ncsnv2_model(config, &random_tensors(config, 1)).unwrap();
    assert_eq!(model.ir_version, IR_VERSION);
    assert_eq!(model.opset_import.len(), 1);
    assert_eq!(model.opset_import[0].version, 17);
    assert_eq!(model.opset_import[0].domain, "");
    assert_eq!(model.producer_name, "traj");
    assert!(model.doc_string.contains("ngf = 2"), "{}", model.doc_string);
    assert!(model.doc_string.contains("nodes = 8"), "{}", model.doc_string);
    let graph = model.graph.as_ref().unwrap();
    let input_names: Vec<&str> = graph.input.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(input_names, ["x", "sigma"]);
    assert_eq!(graph.output.len(), 1);
    assert_eq!(graph.output[0].name, "score");
    // Exactly one node produces the output, and it is the last one.
    assert_eq!(graph.node.last().unwrap().output, ["score"]);
    // The batch dimension is the symbol B in both inputs.
    use tract_onnx::pb::{tensor_shape_proto::dimension::Value as D, type_proto::Value as T};
    for v in &graph.input {
        let Some(T::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.as_ref()) else {
            panic!("{} is not a tensor", v.name);
        };
        let first = t.shape.as_ref().unwrap().dim[0].value.clone();
        assert_eq!(first, Some(D::DimParam("B".to_owned())), "{}", v.name);
    }
    // Every weight is an initializer under its own name, with its values.
    let tensors = random_tensors(config, 1);
    for t in &tensors {
        let init = graph.initializer.iter().find(|i| i.name == t.name).unwrap();
        let dims: Vec<i64> = t.shape.iter().map(|&d| d as i64).collect();
        assert_eq!(init.dims, dims, "{}", t.name);
        let values: Vec<f32> = init
            .raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(values, t.data, "{}", t.name);
    }
    // Each node input is a graph input, an initializer, an earlier node's output, or an
    // omitted optional input (topological order, nothing dangling).
    let mut known: HashSet<&str> = input_names.iter().copied().collect();
    known.extend(graph.initializer.iter().map(|i| i.name.as_str()));
    for node in &graph.node {
        for input in &node.input {
            assert!(
                input.is_empty() || known.contains(input.as_str()),
                "{input} of {}",
                node.name
            );
        }
        known.extend(node.output.iter().map(String::as_str));
    }
    // The bytes decode back to the same model.
    let bytes = write(&model).unwrap();
    assert_eq!(ModelProto::decode(bytes.as_slice()).unwrap(), model);
}

#[test]
fn tract_runs_the_graph_with_finite_output_of_the_right_shape() {
    let config = OnnxConfig::new(2, 8);
    let bytes = model_bytes(config, 7);
    for batch in [1, 3] {
        let (x, sigma) = inputs(batch, 8, 11);
        let out = run_tract(&bytes, &x, &sigma, batch, 8).unwrap();
        assert_eq!(out.len(), batch * ROWS * 8);
        assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
        // Not trivially zero: the network does something.
        assert!(out.iter().any(|v| v.abs() > 1e-6), "{out:?}");
    }
}

#[test]
fn samples_of_a_batch_are_independent_and_divided_by_their_sigma() {
    let config = OnnxConfig::new(3, 6);
    let bytes = model_bytes(config, 3);
    let per_sample = ROWS * 6;
    let (x, sigma) = inputs(3, 6, 5);
    let batched = TractModel::load(&bytes, 3, 6).unwrap().run(&x, &sigma).unwrap();
    let single = TractModel::load(&bytes, 1, 6).unwrap();
    for b in 0..3 {
        let xb = &x[b * per_sample..(b + 1) * per_sample];
        let alone = single.run(xb, &sigma[b..b + 1]).unwrap();
        let scale = alone.iter().fold(0f32, |m, v| m.max(v.abs()));
        for (a, c) in alone.iter().zip(&batched[b * per_sample..(b + 1) * per_sample]) {
            assert!((a - c).abs() <= 1e-5 * scale, "sample {b}: {a} vs {c}");
        }
        // The network is not conditioned on sigma: doubling it halves the score.
        let doubled = single.run(xb, &[2.0 * sigma[b]]).unwrap();
        for (a, d) in alone.iter().zip(&doubled) {
            assert!((a - 2.0 * d).abs() <= 1e-5 * scale, "sample {b}: {a} vs 2 x {d}");
        }
    }
}

#[test]
fn missing_wrong_shaped_and_extra_tensors_are_typed_errors() {
    let config = OnnxConfig::new(2, 8);
    let good = random_tensors(config, 1);
    let name = "res2.0.conv2.conv.weight";
    let pos = good.iter().position(|t| t.name == name).unwrap();

    let mut missing = good.clone();
    missing.remove(pos);
    assert_eq!(
        ncsnv2_model(config, &missing).unwrap_err(),
        OnnxError::MissingTensor {
            name: name.to_owned(),
            shape: vec![4, 2, 3, 3]
        }
    );

    let mut wrong = good.clone();
    wrong[pos].shape = vec![4, 2, 9];
    assert_eq!(
        ncsnv2_model(config, &wrong).unwrap_err(),
        OnnxError::WrongShape {
            name: name.to_owned(),
            expected: vec![4, 2, 3, 3],
            found: vec![4, 2, 9]
        }
    );

    let mut short = good.clone();
    short[pos].data.pop();
    assert_eq!(
        ncsnv2_model(config, &short).unwrap_err(),
        OnnxError::DataLength {
            name: name.to_owned(),
            expected: 72,
            found: 71
        }
    );

    let mut nan = good.clone();
    nan[pos].data[5] = f32::NAN;
    assert_eq!(
        ncsnv2_model(config, &nan).unwrap_err(),
        OnnxError::NonFinite {
            name: name.to_owned(),
            index: 5
        }
    );

    let mut extra = good.clone();
    extra.push(NamedTensor {
        name: "res9.0.conv1.weight".to_owned(),
        shape: vec![1],
        data: vec![0.0],
    });
    assert_eq!(
        ncsnv2_model(config, &extra).unwrap_err(),
        OnnxError::WrongCount {
            expected: 153,
            found: 154,
            unexpected: "res9.0.conv1.weight".to_owned()
        }
    );

    let mut twice = good.clone();
    twice.push(good[pos].clone());
    assert_eq!(
        ncsnv2_model(config, &twice).unwrap_err(),
        OnnxError::DuplicateTensor { name: name.to_owned() }
    );

    // Weights for another width: the first tensor used already has the wrong shape.
    let other = random_tensors(OnnxConfig::new(4, 8), 1);
    assert!(matches!(
        ncsnv2_model(config, &other).unwrap_err(),
        OnnxError::WrongShape { .. }
    ));
    // The order of the tensors does not matter.
    let mut reversed = good.clone();
    reversed.reverse();
    assert_eq!(
        ncsnv2_model(config, &reversed).unwrap(),
        ncsnv2_model(config, &good).unwrap()
    );
}

#[test]
fn bad_configurations_are_typed_errors() {
    let t = random_tensors(OnnxConfig::new(2, 8), 1);
    for (ngf, nodes) in [(1, 8), (0, 8), (MAX_NGF + 1, 8), (2, 7), (2, 0), (2, MAX_NODES + 2)] {
        let err = ncsnv2_model(OnnxConfig::new(ngf, nodes), &t).unwrap_err();
        assert!(matches!(err, OnnxError::InvalidConfig(_)), "{ngf}, {nodes}: {err}");
        assert!(tensor_specs(OnnxConfig::new(ngf, nodes)).is_err());
    }
    for opset in [13, 16, 18] {
        let config = OnnxConfig {
            opset,
            ..OnnxConfig::new(2, 8)
        };
        assert_eq!(
            ncsnv2_model(config, &t).unwrap_err(),
            OnnxError::UnsupportedOpset(opset)
        );
    }
}

#[test]
fn tract_errors_are_typed_not_panics() {
    let config = OnnxConfig::new(2, 8);
    let bytes = model_bytes(config, 1);
    let (x, sigma) = inputs(2, 8, 1);
    let model = TractModel::load(&bytes, 2, 8).unwrap();
    assert_eq!((model.batch(), model.nodes()), (2, 8));
    assert_eq!(
        model.run(&x[1..], &sigma).unwrap_err(),
        OnnxError::InputLength {
            input: "x",
            expected: 96,
            found: 95
        }
    );
    assert_eq!(
        model.run(&x, &sigma[..1]).unwrap_err(),
        OnnxError::InputLength {
            input: "sigma",
            expected: 2,
            found: 1
        }
    );
    // Another column count than the weights were exported for.
    assert_eq!(
        TractModel::load(&bytes, 2, 10).unwrap_err(),
        OnnxError::NodesMismatch {
            exported: 8,
            requested: 10
        }
    );
    assert!(matches!(
        TractModel::load(&bytes, 0, 8).unwrap_err(),
        OnnxError::InvalidConfig(_)
    ));
    // A truncated file and bytes that are not protobuf at all.
    for bad in [&bytes[..bytes.len() / 2], b"not an onnx file".as_slice()] {
        let err = TractModel::load(bad, 1, 8).unwrap_err();
        assert!(matches!(err, OnnxError::Decode(_)), "{err}");
    }
    // Valid protobuf that is not a usable model (an empty message has no graph).
    let err = TractModel::load(&[], 1, 8).unwrap_err();
    assert!(matches!(err, OnnxError::Tract(_)), "{err}");
    // A model whose graph lost a node: tract fails to wire it, with a typed error.
    let mut broken = ncsnv2_model(config, &random_tensors(config, 1)).unwrap();
    broken.graph.as_mut().unwrap().node.remove(3);
    let err = TractModel::load(&write(&broken).unwrap(), 1, 8).unwrap_err();
    assert!(matches!(err, OnnxError::Tract(_)), "{err}");
}
