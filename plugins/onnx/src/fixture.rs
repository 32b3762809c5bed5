//! Small ONNX models made by hand, with known weights: the tests check the plugin's outputs
//! against [`Fixture::eval`] (the same function computed plainly), and the refusals against a
//! model changed in one way. Python's `onnx` is not on the machines that run the tests, and a
//! binary fixture would say nothing of what is in it; this says it in code.
//!
//! The graph is `features -> [Gemm + Relu] -> one Gemm per head [-> Softmax]`, which is what an
//! MLP from PyTorch or scikit-learn exports to, give or take the activation.

use prost::Message;
use tract_onnx::pb;

use crate::model::{FEATURES_KEY, LONG_OUTPUT_KEY};

/// A dense layer: `y = x W + b`, `W` row-major `[inputs, outputs]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    /// `inputs * outputs` weights, row-major.
    pub weights: Vec<f32>,
    /// `outputs` biases.
    pub bias: Vec<f32>,
}

impl Linear {
    /// A layer with weights made from a formula, so a test need not spell them out.
    pub fn from_fn(inputs: usize, outputs: usize, f: impl Fn(usize, usize) -> f32) -> Linear {
        Linear {
            weights: (0..inputs * outputs)
                .map(|k| f(k / outputs, k % outputs))
                .collect(),
            bias: (0..outputs).map(|j| f(inputs, j)).collect(),
        }
    }

    fn outputs(&self) -> usize {
        self.bias.len()
    }

    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let m = self.outputs();
        (0..m)
            .map(|j| {
                self.bias[j]
                    + x.iter()
                        .enumerate()
                        .map(|(i, xi)| xi * self.weights[i * m + j])
                        .sum::<f32>()
            })
            .collect()
    }
}

/// One output of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Head {
    /// The graph output's name (`lane_logits`, `probabilities`, `long`, ...).
    pub name: String,
    /// The layer that computes it from the hidden layer (or the features).
    pub layer: Linear,
    /// A softmax over the layer's outputs (a classifier's probabilities).
    pub softmax: bool,
}

/// A whole model: the input, an optional hidden layer, the heads and the metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Fixture {
    /// The input's second dimension.
    pub width: usize,
    /// `Some(n)`: a fixed batch size (which the plugin refuses); `None`: dynamic (`N`).
    pub fixed_batch: Option<i64>,
    /// A hidden layer with a ReLU, or none.
    pub hidden: Option<Linear>,
    /// The outputs.
    pub heads: Vec<Head>,
    /// `metadata_props`.
    pub metadata: Vec<(String, String)>,
}

impl Fixture {
    /// A policy with both outputs: `lane_logits` [N, 3] and `long` [N, 1] (an acceleration),
    /// over a hidden layer of 8, with the features metadata `features`.
    pub fn policy(width: usize, features: &str) -> Fixture {
        let hidden = 8;
        Fixture {
            width,
            fixed_batch: None,
            hidden: Some(Linear::from_fn(width, hidden, |i, j| {
                ((i * 7 + j * 3) % 11) as f32 / 11.0 - 0.4
            })),
            heads: vec![
                Head {
                    name: "lane_logits".into(),
                    layer: Linear::from_fn(hidden, 3, |i, j| ((i * 5 + j * 2) % 7) as f32 / 7.0 - 0.5),
                    softmax: false,
                },
                Head {
                    name: "long".into(),
                    layer: Linear::from_fn(hidden, 1, |i, _| ((i % 5) as f32 - 2.0) / 10.0),
                    softmax: false,
                },
            ],
            metadata: vec![
                (FEATURES_KEY.into(), features.into()),
                (LONG_OUTPUT_KEY.into(), "accel".into()),
            ],
        }
    }

    /// The heads' outputs for one row of features, computed plainly: what the model must give.
    pub fn eval(&self, x: &[f32]) -> Vec<Vec<f32>> {
        let h = match &self.hidden {
            Some(l) => l.apply(x).into_iter().map(|v| v.max(0.0)).collect(),
            None => x.to_vec(),
        };
        self.heads
            .iter()
            .map(|head| {
                let y = head.layer.apply(&h);
                if head.softmax {
                    let max = y.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
                    let e: Vec<f32> = y.iter().map(|v| (v - max).exp()).collect();
                    let s: f32 = e.iter().sum();
                    e.into_iter().map(|v| v / s).collect()
                } else {
                    y
                }
            })
            .collect()
    }

    /// The model as ONNX bytes (opset 13).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut nodes = Vec::new();
        let mut initializer = Vec::new();
        let mut from = "features".to_string();
        let mut from_width = self.width;
        if let Some(l) = &self.hidden {
            gemm(
                &mut nodes,
                &mut initializer,
                "hidden",
                &from,
                from_width,
                l,
                "hidden_pre",
            );
            nodes.push(node("Relu", &["hidden_pre"], "hidden"));
            from = "hidden".into();
            from_width = l.outputs();
        }
        let mut output = Vec::new();
        for head in &self.heads {
            let out = if head.softmax {
                format!("{}_pre", head.name)
            } else {
                head.name.clone()
            };
            gemm(
                &mut nodes,
                &mut initializer,
                &head.name,
                &from,
                from_width,
                &head.layer,
                &out,
            );
            if head.softmax {
                let mut n = node("Softmax", &[&out], &head.name);
                n.attribute.push(int_attr("axis", 1));
                nodes.push(n);
            }
            output.push(value_info(&head.name, None, Some(head.layer.outputs() as i64)));
        }
        let graph = pb::GraphProto {
            node: nodes,
            name: "laneplay_fixture".into(),
            initializer,
            input: vec![value_info("features", self.fixed_batch, Some(self.width as i64))],
            output,
            ..Default::default()
        };
        let model = pb::ModelProto {
            ir_version: 7,
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: 13,
            }],
            producer_name: "laneplay-onnx fixture".into(),
            graph: Some(graph),
            metadata_props: self
                .metadata
                .iter()
                .map(|(key, value)| pb::StringStringEntryProto {
                    key: key.clone(),
                    value: value.clone(),
                })
                .collect(),
            ..Default::default()
        };
        model.encode_to_vec()
    }
}

fn node(op: &str, inputs: &[&str], output: &str) -> pb::NodeProto {
    pb::NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: format!("{op}_{output}"),
        op_type: op.into(),
        ..Default::default()
    }
}

fn int_attr(name: &str, i: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i,
        ..Default::default()
    }
}

fn gemm(
    nodes: &mut Vec<pb::NodeProto>,
    initializer: &mut Vec<pb::TensorProto>,
    prefix: &str,
    input: &str,
    inputs: usize,
    layer: &Linear,
    output: &str,
) {
    let (w, b) = (format!("{prefix}_W"), format!("{prefix}_b"));
    initializer.push(float_tensor(
        &w,
        &[inputs as i64, layer.outputs() as i64],
        &layer.weights,
    ));
    initializer.push(float_tensor(&b, &[layer.outputs() as i64], &layer.bias));
    nodes.push(node("Gemm", &[input, &w, &b], output));
}

fn float_tensor(name: &str, dims: &[i64], values: &[f32]) -> pb::TensorProto {
    pb::TensorProto {
        dims: dims.to_vec(),
        data_type: pb::tensor_proto::DataType::Float as i32,
        float_data: values.to_vec(),
        name: name.into(),
        ..Default::default()
    }
}

/// A float32 value `[batch, width]`: `batch` None is the dynamic `N`.
fn value_info(name: &str, batch: Option<i64>, width: Option<i64>) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{Dimension, dimension::Value};
    let dim = |v: Value| Dimension {
        denotation: String::new(),
        value: Some(v),
    };
    let mut dims = vec![dim(
        batch.map_or_else(|| Value::DimParam("N".into()), Value::DimValue)
    )];
    dims.extend(width.map(|w| dim(Value::DimValue(w))));
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: Some(pb::TensorShapeProto { dim: dims }),
            })),
        }),
        doc_string: String::new(),
    }
}
