//! The NCSNv2 score network as an ONNX model, written with the prost types of
//! `tract_onnx::pb` (libtorch has no ONNX exporter), and read back with tract-onnx.
//!
//! The graph is the tch model of `host-train/src/model` operator for operator:
//!
//! - inputs `x` `[B, 1, 6, n]` f32 (the scaled image, data in [0, 1]; `B` is a symbolic
//!   dimension) and `sigma` `[B]` f32 (each sample's noise level);
//! - output `score` `[B, 1, 6, n]` f32, the network output divided by `sigma` (the division
//!   is inside the graph, as is the map `h = 2x - 1`);
//! - every weight is an f32 initializer named by its PyTorch `state_dict` name and kept at
//!   its `state_dict` shape; InstanceNorm++ is spelled out in ReduceMean / ReduceSum / Sub /
//!   Mul / Div / Sqrt, the rest is Conv, Elu, Add, AveragePool, MaxPool and a bilinear
//!   Resize with aligned corners;
//! - opset 17 (IR version 8), producer `traj`.
//!
//! [`ncsnv2_model`] checks the tensors it is given against what the graph needs
//! ([`tensor_specs`]) and fails with a typed [`OnnxError`]; [`write()`] encodes the model;
//! [`TractModel`] / [`run_tract`] load the bytes back and run them.

mod ncsnv2;
mod proto;
mod run;

use std::collections::{HashMap, HashSet};
use std::fmt;

use prost::Message;
use tract_onnx::pb::{ModelProto, OperatorSetIdProto, StringStringEntryProto};

pub use run::{TractModel, run_tract};

use crate::NamedTensor;
use ncsnv2::{INPUT_SIGMA, INPUT_X, OUTPUT, ROWS};
use proto::{Dim, f32_tensor, f32_value_info};

/// The ONNX operator set the graph is written for. Opset 18 moves the axes of ReduceMean
/// from an attribute to an input, so the graph is valid for exactly this version.
pub const OPSET: i64 = 17;

/// The ONNX IR version that goes with [`OPSET`] (IR 8 introduced opset 17).
pub const IR_VERSION: i64 = 8;

/// The largest `ngf` accepted: far above any trained width (the paper's largest is 64), and
/// small enough that no shape or parameter count can overflow.
pub const MAX_NGF: usize = 1 << 12;

/// The largest column count accepted, for the same reason as [`MAX_NGF`].
pub const MAX_NODES: usize = 1 << 20;

/// What to export.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OnnxConfig {
    /// The network width `f` (filters of the first stage), at least 2: InstanceNorm++ divides
    /// by `channels - 1`, so a one-channel stage (`ngf = 1`) gives NaN (also in tch).
    pub ngf: usize,
    /// Image columns `n` (trajectory nodes): even (the network halves it) and at least 2.
    pub nodes: usize,
    /// The operator set; must be [`OPSET`].
    pub opset: i64,
}

impl OnnxConfig {
    /// `ngf` and `nodes` at opset [`OPSET`].
    pub fn new(ngf: usize, nodes: usize) -> Self {
        OnnxConfig {
            ngf,
            nodes,
            opset: OPSET,
        }
    }

    fn validate(&self) -> Result<(), OnnxError> {
        if self.opset != OPSET {
            return Err(OnnxError::UnsupportedOpset(self.opset));
        }
        if !(2..=MAX_NGF).contains(&self.ngf) {
            return Err(OnnxError::InvalidConfig(format!(
                "ngf must be in 2..={MAX_NGF} (InstanceNorm++ divides by channels - 1), got {}",
                self.ngf
            )));
        }
        if !(2..=MAX_NODES).contains(&self.nodes) || !self.nodes.is_multiple_of(2) {
            return Err(OnnxError::InvalidConfig(format!(
                "nodes must be even and in 2..={MAX_NODES}, got {}",
                self.nodes
            )));
        }
        Ok(())
    }
}

/// A weight the graph needs: its `state_dict` name and shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSpec {
    /// The `state_dict` name, for example `res1.0.conv1.weight`.
    pub name: String,
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
}

/// Why a model could not be built or run.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum OnnxError {
    /// `ngf`, `nodes` or a batch size out of range (the message says which and why).
    InvalidConfig(String),
    /// An opset other than [`OPSET`] was asked for.
    UnsupportedOpset(i64),
    /// Two tensors have the same name.
    DuplicateTensor {
        /// The repeated name.
        name: String,
    },
    /// The graph needs a tensor that was not given.
    MissingTensor {
        /// Its `state_dict` name.
        name: String,
        /// The shape the graph needs.
        shape: Vec<usize>,
    },
    /// A tensor has another shape than the graph needs.
    WrongShape {
        /// Its name.
        name: String,
        /// The shape the graph needs.
        expected: Vec<usize>,
        /// The tensor's shape.
        found: Vec<usize>,
    },
    /// A tensor's data does not have `shape.iter().product()` values.
    DataLength {
        /// Its name.
        name: String,
        /// Values the shape calls for.
        expected: usize,
        /// Values present.
        found: usize,
    },
    /// A weight is NaN or infinite (a diverged or corrupted checkpoint).
    NonFinite {
        /// Its name.
        name: String,
        /// The row-major index of the first such value.
        index: usize,
    },
    /// More tensors were given than the graph uses (every needed one was present).
    WrongCount {
        /// Tensors the graph uses.
        expected: usize,
        /// Tensors given.
        found: usize,
        /// The first given name (in the given order) that the graph does not use.
        unexpected: String,
    },
    /// An input slice for [`TractModel::run`] has the wrong length.
    InputLength {
        /// `"x"` or `"sigma"`.
        input: &'static str,
        /// Values the loaded shape calls for.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// The bytes are not a protobuf `ModelProto` (prost's message).
    Decode(String),
    /// [`TractModel::load`] was asked for another column count than the file's `x` has.
    NodesMismatch {
        /// The width the model was exported (and trained) for.
        exported: usize,
        /// The width asked for.
        requested: usize,
    },
    /// tract-onnx could not load, optimise or run the model (its message, with causes).
    Tract(String),
}

impl fmt::Display for OnnxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OnnxError::InvalidConfig(m) => write!(f, "invalid ONNX export configuration: {m}"),
            OnnxError::UnsupportedOpset(v) => {
                write!(f, "opset {v} is not supported: the graph is written for opset {OPSET}")
            }
            OnnxError::DuplicateTensor { name } => write!(f, "tensor {name} is given twice"),
            OnnxError::MissingTensor { name, shape } => {
                write!(f, "tensor {name} {shape:?} is missing")
            }
            OnnxError::WrongShape { name, expected, found } => {
                write!(f, "tensor {name} has shape {found:?}, the graph needs {expected:?}")
            }
            OnnxError::DataLength { name, expected, found } => {
                write!(f, "tensor {name} holds {found} values, its shape calls for {expected}")
            }
            OnnxError::NonFinite { name, index } => {
                write!(f, "tensor {name} has a non-finite value at index {index}")
            }
            OnnxError::WrongCount {
                expected,
                found,
                unexpected,
            } => write!(
                f,
                "{found} tensors given, the graph uses {expected}; {unexpected} is not used"
            ),
            OnnxError::InputLength { input, expected, found } => {
                write!(f, "input {input} has {found} values, {expected} expected")
            }
            OnnxError::Decode(m) => write!(f, "not an ONNX model: {m}"),
            OnnxError::NodesMismatch { exported, requested } => {
                write!(f, "the model was exported for {exported} nodes, {requested} asked for")
            }
            OnnxError::Tract(m) => write!(f, "tract-onnx: {m}"),
        }
    }
}

impl std::error::Error for OnnxError {}

/// The weights NCSNv2 needs for `config`, in order of first use in the graph: 153 tensors
/// holding `1811 f^2 + 141 f + 1` values for `f = ngf` (ermongroup/ncsnv2).
pub fn tensor_specs(config: OnnxConfig) -> Result<Vec<TensorSpec>, OnnxError> {
    config.validate()?;
    Ok(ncsnv2::walk(config.ngf, config.nodes).specs)
}

/// Builds the NCSNv2 graph for `config` with the weights `tensors` (any order).
///
/// Every tensor must be one the graph uses, exactly once, with the shape it needs and finite
/// values; otherwise a typed error names the first offender (checked in this order:
/// configuration, duplicates, then per needed tensor missing / shape / data length /
/// non-finite, then unused extras).
pub fn ncsnv2_model(config: OnnxConfig, tensors: &[NamedTensor]) -> Result<ModelProto, OnnxError> {
    config.validate()?;
    let walk = ncsnv2::walk(config.ngf, config.nodes);
    let mut initializer = weights(&walk.specs, tensors)?;
    initializer.extend(walk.graph.constants);

    let (ngf, nodes) = (config.ngf, config.nodes);
    let image = [
        Dim::Symbol("B"),
        Dim::Fixed(1),
        Dim::Fixed(ROWS as i64),
        Dim::Fixed(nodes as i64),
    ];
    let graph = tract_onnx::pb::GraphProto {
        name: "ncsnv2".to_owned(),
        node: walk.graph.nodes,
        initializer,
        input: vec![
            f32_value_info(
                INPUT_X,
                &image,
                "the scaled image: row 0 t / t_max, rows 1-4 the scaled states, row 5 zero; data in [0, 1]",
            ),
            f32_value_info(INPUT_SIGMA, &[Dim::Symbol("B")], "each sample's noise level (> 0)"),
        ],
        output: vec![f32_value_info(
            OUTPUT,
            &image,
            "the score s(x, sigma) = net(2 x - 1) / sigma",
        )],
        ..Default::default()
    };
    let meta = |key: &str, value: String| StringStringEntryProto {
        key: key.to_owned(),
        value,
    };
    Ok(ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "traj".to_owned(),
        producer_version: env!("CARGO_PKG_VERSION").to_owned(),
        model_version: 1,
        doc_string: format!(
            "NCSNv2 score network (ermongroup/ncsnv2) for a 1 x {ROWS} x {nodes} image: \
             ngf = {ngf}, nodes = {nodes}. Inputs x [B, 1, {ROWS}, {nodes}] in [0, 1] and \
             sigma [B]; output score [B, 1, {ROWS}, {nodes}] = net(2 x - 1) / sigma. \
             Weights are named by their PyTorch state_dict names."
        ),
        graph: Some(graph),
        metadata_props: vec![
            meta("architecture", "ncsnv2".to_owned()),
            meta("ngf", ngf.to_string()),
            meta("nodes", nodes.to_string()),
        ],
        ..Default::default()
    })
}

/// The protobuf encoding of `model`: the bytes of a `.onnx` file.
///
/// Errors: none today (prost encoding cannot fail into a `Vec`); the `Result` keeps the
/// signature stable should a size limit be checked here (protobuf messages must stay under
/// 2 GiB, about 500 M f32 weights, far above [`MAX_NGF`]'s networks of interest).
pub fn write(model: &ModelProto) -> Result<Vec<u8>, OnnxError> {
    Ok(model.encode_to_vec())
}

/// The initializers for `specs` from `tensors`, in the order of `specs`.
fn weights(specs: &[TensorSpec], tensors: &[NamedTensor]) -> Result<Vec<tract_onnx::pb::TensorProto>, OnnxError> {
    let mut by_name: HashMap<&str, &NamedTensor> = HashMap::with_capacity(tensors.len());
    for t in tensors {
        if by_name.insert(t.name.as_str(), t).is_some() {
            return Err(OnnxError::DuplicateTensor { name: t.name.clone() });
        }
    }
    let mut out = Vec::with_capacity(specs.len());
    for spec in specs {
        let t = by_name
            .get(spec.name.as_str())
            .ok_or_else(|| OnnxError::MissingTensor {
                name: spec.name.clone(),
                shape: spec.shape.clone(),
            })?;
        if t.shape != spec.shape {
            return Err(OnnxError::WrongShape {
                name: spec.name.clone(),
                expected: spec.shape.clone(),
                found: t.shape.clone(),
            });
        }
        if t.data.len() != t.numel() {
            return Err(OnnxError::DataLength {
                name: t.name.clone(),
                expected: t.numel(),
                found: t.data.len(),
            });
        }
        if let Some(index) = t.data.iter().position(|v| !v.is_finite()) {
            return Err(OnnxError::NonFinite {
                name: t.name.clone(),
                index,
            });
        }
        out.push(f32_tensor(&t.name, &t.shape, &t.data));
    }
    if tensors.len() != specs.len() {
        // Every needed name was found and names are unique, so there are extras.
        let needed: HashSet<&str> = specs.iter().map(|s| s.name.as_str()).collect();
        let unexpected = tensors
            .iter()
            .find(|t| !needed.contains(t.name.as_str()))
            .map(|t| t.name.clone())
            .unwrap_or_default();
        return Err(OnnxError::WrongCount {
            expected: specs.len(),
            found: tensors.len(),
            unexpected,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests;
