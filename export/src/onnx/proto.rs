//! A small builder for ONNX graphs on top of the prost types of `tract_onnx::pb`: nodes with
//! attributes, constant initializers, and unique names for intermediate values.
//!
//! It knows nothing about NCSNv2; [`super::ncsnv2`] describes the network with it.

use tract_onnx::pb::{
    AttributeProto, NodeProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
    attribute_proto::AttributeType, tensor_proto::DataType, tensor_shape_proto::Dimension,
    tensor_shape_proto::dimension::Value as DimValue, type_proto,
};

/// An attribute value of a node.
pub(crate) enum Attr {
    /// A single float (`f`).
    Float(f32),
    /// A single integer (`i`).
    Int(i64),
    /// A list of integers (`ints`), for kernel shapes, pads, strides, dilations, axes.
    Ints(Vec<i64>),
    /// A string (`s`), for modes.
    Str(&'static str),
}

/// One dimension of a graph input or output: fixed, or a named symbol such as `"B"`.
pub(crate) enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A symbolic size, the same symbol meaning the same size everywhere in the graph.
    Symbol(&'static str),
}

/// The nodes and constant initializers of a graph under construction.
///
/// Intermediate values get names `"{scope}/{op}:{k}"` with a counter `k`, so that they can
/// never collide with each other, with the graph inputs, or with the `state_dict` names of
/// the weights (which contain no `/`).
#[derive(Default)]
pub(crate) struct GraphBuilder {
    /// Nodes in topological order (each is appended after the nodes producing its inputs).
    pub(crate) nodes: Vec<NodeProto>,
    /// Constants the graph itself needs (shapes, axes, scalars), as opposed to weights.
    pub(crate) constants: Vec<TensorProto>,
    counter: usize,
}

impl GraphBuilder {
    /// Appends a node `op_type(inputs) -> output` and returns the output's name.
    ///
    /// `scope` is the `state_dict` prefix of the layer the node belongs to (for example
    /// `res1.0.normalize1`), which also becomes the node's name, so that Netron shows where
    /// each node comes from. An empty input name marks an omitted optional input.
    pub(crate) fn node(
        &mut self,
        scope: &str,
        op_type: &str,
        inputs: &[&str],
        attrs: Vec<(&'static str, Attr)>,
    ) -> String {
        let output = format!("{scope}/{op_type}:{}", self.counter);
        self.counter += 1;
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| (*s).to_owned()).collect(),
            output: vec![output.clone()],
            name: output.clone(),
            op_type: op_type.to_owned(),
            attribute: attrs.into_iter().map(|(n, a)| attribute(n, a)).collect(),
            ..NodeProto::default()
        });
        output
    }

    /// Adds (once) an f32 scalar constant named `name` and returns the name.
    pub(crate) fn scalar_f32(&mut self, name: &str, value: f32) -> String {
        if !self.constants.iter().any(|t| t.name == name) {
            self.constants.push(f32_tensor(name, &[], &[value]));
        }
        name.to_owned()
    }

    /// Adds (once) a 1-D f32 constant named `name` and returns the name.
    pub(crate) fn vector_f32(&mut self, name: &str, values: &[f32]) -> String {
        if !self.constants.iter().any(|t| t.name == name) {
            self.constants.push(f32_tensor(name, &[values.len()], values));
        }
        name.to_owned()
    }

    /// Adds (once) a 1-D int64 constant named `name` (a shape or a list of axes) and returns
    /// the name.
    pub(crate) fn vector_i64(&mut self, name: &str, values: &[i64]) -> String {
        if !self.constants.iter().any(|t| t.name == name) {
            let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            self.constants.push(TensorProto {
                dims: vec![values.len() as i64],
                data_type: DataType::Int64 as i32,
                name: name.to_owned(),
                raw_data: raw,
                ..TensorProto::default()
            });
        }
        name.to_owned()
    }
}

/// An f32 tensor stored as little-endian `raw_data` (ONNX requires little-endian raw data;
/// it is also the most compact encoding).
pub(crate) fn f32_tensor(name: &str, shape: &[usize], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: shape.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        name: name.to_owned(),
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..TensorProto::default()
    }
}

/// A graph input or output: an f32 tensor of the given dimensions.
pub(crate) fn f32_value_info(name: &str, dims: &[Dim], doc: &str) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| Dimension {
            value: Some(match d {
                Dim::Fixed(n) => DimValue::DimValue(*n),
                Dim::Symbol(s) => DimValue::DimParam((*s).to_owned()),
            }),
            ..Dimension::default()
        })
        .collect();
    ValueInfoProto {
        name: name.to_owned(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::Float as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
            ..TypeProto::default()
        }),
        doc_string: doc.to_owned(),
    }
}

fn attribute(name: &str, value: Attr) -> AttributeProto {
    let mut a = AttributeProto {
        name: name.to_owned(),
        ..AttributeProto::default()
    };
    match value {
        Attr::Float(f) => {
            a.r#type = AttributeType::Float as i32;
            a.f = f;
        }
        Attr::Int(i) => {
            a.r#type = AttributeType::Int as i32;
            a.i = i;
        }
        Attr::Ints(v) => {
            a.r#type = AttributeType::Ints as i32;
            a.ints = v;
        }
        Attr::Str(s) => {
            a.r#type = AttributeType::String as i32;
            a.s = s.as_bytes().to_vec();
        }
    }
    a
}
