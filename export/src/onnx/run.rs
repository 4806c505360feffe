//! Loading an exported model back with tract-onnx and running it: the export's own check,
//! and a second CPU inference engine for the benchmarks.

use std::fmt;

use prost::Message;
use tract_onnx::pb::ModelProto;
use tract_onnx::pb::tensor_shape_proto::dimension::Value as DimValue;
use tract_onnx::pb::type_proto::Value as TypeValue;
use tract_onnx::prelude::*;

use super::OnnxError;
use super::ncsnv2::{INPUT_SIGMA, INPUT_X, ROWS};

/// An exported NCSNv2 loaded by tract-onnx for one fixed batch size, optimised and ready to
/// run any number of times.
pub struct TractModel {
    plan: Arc<TypedRunnableModel>,
    batch: usize,
    nodes: usize,
}

impl TractModel {
    /// Parses `model_bytes` (an ONNX file as written by [`super::write`]), fixes the batch
    /// size to `batch` and the columns to `nodes` (the inputs become `x` `[batch, 1, 6,
    /// nodes]` and `sigma` `[batch]`), then type-checks and optimises the graph.
    ///
    /// Errors: [`OnnxError::InvalidConfig`] for `batch == 0`, `nodes == 0` or an input size
    /// that overflows `usize`; [`OnnxError::Decode`] when the bytes are not a protobuf
    /// `ModelProto`; [`OnnxError::NodesMismatch`] when the file's `x` has another fixed width;
    /// [`OnnxError::Tract`] when tract rejects the graph or the shapes.
    pub fn load(model_bytes: &[u8], batch: usize, nodes: usize) -> Result<Self, OnnxError> {
        let x_len = batch.checked_mul(ROWS).and_then(|v| v.checked_mul(nodes));
        if batch == 0 || nodes == 0 || x_len.is_none() {
            return Err(OnnxError::InvalidConfig(format!(
                "batch ({batch}) and nodes ({nodes}) must be positive and batch x 6 x nodes \
                 must fit in usize"
            )));
        }
        let proto = ModelProto::decode(model_bytes).map_err(|e| OnnxError::Decode(e.to_string()))?;
        // The graph is fully convolutional, so tract would run it at any width; the weights
        // were trained for one, which the file records as the last dimension of `x`.
        if let Some(exported) = exported_nodes(&proto)
            && exported != nodes
        {
            return Err(OnnxError::NodesMismatch {
                exported,
                requested: nodes,
            });
        }
        let plan = (|| -> TractResult<Arc<TypedRunnableModel>> {
            let model = tract_onnx::onnx()
                .model_for_proto_model(&proto)?
                .with_input_names([INPUT_X, INPUT_SIGMA])?
                .with_input_fact(0, f32::fact([batch, 1, ROWS, nodes]).into())?
                .with_input_fact(1, f32::fact([batch]).into())?;
            model.into_optimized()?.into_runnable()
        })()
        .map_err(|e| OnnxError::Tract(format!("{e:#}")))?;
        Ok(TractModel { plan, batch, nodes })
    }

    /// The batch size the model was loaded for.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The column count the model was loaded for.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// The score for `x` (`[batch, 1, 6, nodes]` row-major, the scaled image in [0, 1]) and
    /// `sigma` (`[batch]`, each sample's noise level): `[batch, 1, 6, nodes]` row-major.
    ///
    /// Errors: [`OnnxError::InputLength`] when a slice does not have the loaded shape's
    /// length; [`OnnxError::Tract`] when evaluation fails or the output has an unexpected
    /// shape or type.
    pub fn run(&self, x: &[f32], sigma: &[f32]) -> Result<Vec<f32>, OnnxError> {
        let x_len = self.batch * ROWS * self.nodes;
        if x.len() != x_len {
            return Err(OnnxError::InputLength {
                input: INPUT_X,
                expected: x_len,
                found: x.len(),
            });
        }
        if sigma.len() != self.batch {
            return Err(OnnxError::InputLength {
                input: INPUT_SIGMA,
                expected: self.batch,
                found: sigma.len(),
            });
        }
        let tract = |e: TractError| OnnxError::Tract(format!("{e:#}"));
        let x = Tensor::from_shape(&[self.batch, 1, ROWS, self.nodes], x).map_err(tract)?;
        let sigma = Tensor::from_shape(&[self.batch], sigma).map_err(tract)?;
        let outputs = self
            .plan
            .run(tvec![x.into_tvalue(), sigma.into_tvalue()])
            .map_err(tract)?;
        let score = outputs
            .first()
            .ok_or_else(|| OnnxError::Tract("the model has no output".to_owned()))?;
        if score.shape() != [self.batch, 1, ROWS, self.nodes] {
            return Err(OnnxError::Tract(format!(
                "output shape {:?}, expected [{}, 1, {ROWS}, {}]",
                score.shape(),
                self.batch,
                self.nodes
            )));
        }
        let values = score
            .try_as_plain_ram()
            .and_then(|view| Ok(view.as_slice::<f32>()?.to_vec()))
            .map_err(tract)?;
        Ok(values)
    }
}

impl fmt::Debug for TractModel {
    // The plan's own Debug prints every constant of the graph: keep it out.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TractModel")
            .field("batch", &self.batch)
            .field("nodes", &self.nodes)
            .finish_non_exhaustive()
    }
}

/// The fixed last dimension of the graph input `x`, if the file declares one.
fn exported_nodes(proto: &ModelProto) -> Option<usize> {
    let input = proto.graph.as_ref()?.input.iter().find(|i| i.name == INPUT_X)?;
    let TypeValue::TensorType(tensor) = input.r#type.as_ref()?.value.as_ref()?;
    match tensor.shape.as_ref()?.dim.last()?.value.as_ref()? {
        DimValue::DimValue(n) => usize::try_from(*n).ok(),
        DimValue::DimParam(_) => None,
    }
}

/// Loads `model_bytes` with tract for `batch` samples of `nodes` columns and runs it once:
/// [`TractModel::load`] then [`TractModel::run`]. Returns the score `[batch, 1, 6, nodes]`
/// row-major.
pub fn run_tract(
    model_bytes: &[u8],
    x: &[f32],
    sigma: &[f32],
    batch: usize,
    nodes: usize,
) -> Result<Vec<f32>, OnnxError> {
    TractModel::load(model_bytes, batch, nodes)?.run(x, sigma)
}
