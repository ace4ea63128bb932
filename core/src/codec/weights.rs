//! The codec file: a safetensors file holding the encoder's linear and
//! BatchNorm parameters, the decoder's linear parameters, the validation
//! vocabulary's embeddings, and metadata (id, D, k, how it was trained).
//!
//! Tensor names: `encoder.{i}.weight` `[out, in]`, `encoder.{i}.bias`, and for
//! every encoder layer but the last `encoder.{i}.bn.{gamma,beta,mean,var}`;
//! `decoder.{i}.weight`, `decoder.{i}.bias`; `vocabulary` `[C, D]`.

use std::collections::HashMap;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::CodecError;

/// Value of the `format` metadata entry.
pub const FORMAT: &str = "cograph-codec/1";

/// One linear layer, row-major `[outputs, inputs]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearWeights {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `outputs × inputs`, row-major.
    pub weight: Vec<f32>,
    /// `outputs`.
    pub bias: Vec<f32>,
}

/// BatchNorm1d parameters and running statistics (inference uses the latter).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchNormWeights {
    /// Scale.
    pub gamma: Vec<f32>,
    /// Shift.
    pub beta: Vec<f32>,
    /// Running mean.
    pub mean: Vec<f32>,
    /// Running variance.
    pub var: Vec<f32>,
}

/// Everything a codec file holds, unfolded, as training leaves it.
#[derive(Clone, Debug, PartialEq)]
pub struct CodecWeights {
    /// Codec id, e.g. `minilm-indoor-k3`.
    pub id: String,
    /// How it was trained (data, loss, epochs, seed, ...), free-form JSON.
    pub training: serde_json::Value,
    /// BatchNorm epsilon.
    pub bn_eps: f32,
    /// Encoder layers; every one but the last has a BatchNorm (then ReLU).
    pub encoder: Vec<(LinearWeights, Option<BatchNormWeights>)>,
    /// Decoder layers; ReLU between them.
    pub decoder: Vec<LinearWeights>,
    /// Labels of the validation vocabulary, in the order of `vocabulary`.
    pub vocabulary_labels: Vec<String>,
    /// `C × D` unit-norm embeddings of the labels, for pre-compression validation.
    pub vocabulary: Vec<f32>,
}

impl CodecWeights {
    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.encoder.first().map_or(0, |(l, _)| l.inputs)
    }

    /// Code length k.
    pub fn code_len(&self) -> usize {
        self.encoder.last().map_or(0, |(l, _)| l.outputs)
    }

    /// Serializes to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CodecError> {
        let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let mut push = |name: String, shape: Vec<usize>, data: &[f32]| {
            tensors.push((name, shape, f32_bytes(data)));
        };
        for (i, (l, bn)) in self.encoder.iter().enumerate() {
            push(
                format!("encoder.{i}.weight"),
                vec![l.outputs, l.inputs],
                &l.weight,
            );
            push(format!("encoder.{i}.bias"), vec![l.outputs], &l.bias);
            if let Some(bn) = bn {
                for (part, v) in [
                    ("gamma", &bn.gamma),
                    ("beta", &bn.beta),
                    ("mean", &bn.mean),
                    ("var", &bn.var),
                ] {
                    push(format!("encoder.{i}.bn.{part}"), vec![v.len()], v);
                }
            }
        }
        for (i, l) in self.decoder.iter().enumerate() {
            push(
                format!("decoder.{i}.weight"),
                vec![l.outputs, l.inputs],
                &l.weight,
            );
            push(format!("decoder.{i}.bias"), vec![l.outputs], &l.bias);
        }
        let c = self.vocabulary_labels.len();
        push("vocabulary".into(), vec![c, self.dim()], &self.vocabulary);

        let labels = serde_json::to_string(&self.vocabulary_labels).map_err(file_err)?;
        let meta = HashMap::from([
            ("format".to_owned(), FORMAT.to_owned()),
            ("id".to_owned(), self.id.clone()),
            ("dim".to_owned(), self.dim().to_string()),
            ("code_len".to_owned(), self.code_len().to_string()),
            ("bn_eps".to_owned(), self.bn_eps.to_string()),
            ("training".to_owned(), self.training.to_string()),
            ("vocabulary_labels".to_owned(), labels),
        ]);
        write_f32(&tensors, meta)
    }

    /// Reads safetensors bytes, checking every shape.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CodecError> {
        let (st, meta) = open(bytes, FORMAT)?;
        let get = |k: &'static str| meta.get(k).ok_or(CodecError::BadMetadata(k));
        let id = get("id")?.clone();
        let dim: usize = get("dim")?
            .parse()
            .map_err(|_| CodecError::BadMetadata("dim"))?;
        let code_len: usize = get("code_len")?
            .parse()
            .map_err(|_| CodecError::BadMetadata("code_len"))?;
        let bn_eps: f32 = get("bn_eps")?
            .parse()
            .map_err(|_| CodecError::BadMetadata("bn_eps"))?;
        let training = serde_json::from_str(get("training")?)
            .map_err(|_| CodecError::BadMetadata("training"))?;
        let vocabulary_labels: Vec<String> = serde_json::from_str(get("vocabulary_labels")?)
            .map_err(|_| CodecError::BadMetadata("vocabulary_labels"))?;

        let tensor = |name: &str, shape: &[usize]| read_f32(&st, name, shape);
        let linear = |prefix: &str, inputs: usize| -> Result<LinearWeights, CodecError> {
            let wname = format!("{prefix}.weight");
            let t = st
                .tensor(&wname)
                .map_err(|_| CodecError::MissingTensor(wname.clone()))?;
            let outputs = match t.shape() {
                [o, i] if *i == inputs && *o > 0 => *o,
                s => {
                    return Err(CodecError::Shape(format!(
                        "{wname}: {s:?}, expected [_, {inputs}]"
                    )));
                }
            };
            Ok(LinearWeights {
                inputs,
                outputs,
                weight: tensor(&wname, &[outputs, inputs])?,
                bias: tensor(&format!("{prefix}.bias"), &[outputs])?,
            })
        };

        let mut encoder = Vec::new();
        let mut width = dim;
        while st
            .tensor(&format!("encoder.{}.weight", encoder.len()))
            .is_ok()
        {
            let i = encoder.len();
            let l = linear(&format!("encoder.{i}"), width)?;
            width = l.outputs;
            let bn = if st.tensor(&format!("encoder.{i}.bn.gamma")).is_ok() {
                let part = |p: &str| tensor(&format!("encoder.{i}.bn.{p}"), &[width]);
                Some(BatchNormWeights {
                    gamma: part("gamma")?,
                    beta: part("beta")?,
                    mean: part("mean")?,
                    var: part("var")?,
                })
            } else {
                None
            };
            encoder.push((l, bn));
        }
        if encoder.is_empty() || width != code_len {
            return Err(CodecError::Shape(format!(
                "encoder ends at width {width}, metadata says k = {code_len}"
            )));
        }
        let mut decoder = Vec::new();
        width = code_len;
        while st
            .tensor(&format!("decoder.{}.weight", decoder.len()))
            .is_ok()
        {
            let l = linear(&format!("decoder.{}", decoder.len()), width)?;
            width = l.outputs;
            decoder.push(l);
        }
        if decoder.is_empty() || width != dim {
            return Err(CodecError::Shape(format!(
                "decoder ends at width {width}, metadata says D = {dim}"
            )));
        }
        let vocabulary = tensor("vocabulary", &[vocabulary_labels.len(), dim])?;
        Ok(Self {
            id,
            training,
            bn_eps,
            encoder,
            decoder,
            vocabulary_labels,
            vocabulary,
        })
    }
}

/// The tensors and metadata of a safetensors file whose `format` entry is
/// `format`.
pub(super) fn open<'a>(
    bytes: &'a [u8],
    format: &str,
) -> Result<(SafeTensors<'a>, HashMap<String, String>), CodecError> {
    let st = SafeTensors::deserialize(bytes).map_err(file_err)?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(file_err)?;
    let meta = header.metadata().clone().unwrap_or_default();
    if meta.get("format").map(String::as_str) != Some(format) {
        return Err(CodecError::BadMetadata("format"));
    }
    Ok((st, meta))
}

/// The F32 tensor `name` of `st`, checked to have `shape`.
pub(super) fn read_f32(
    st: &SafeTensors,
    name: &str,
    shape: &[usize],
) -> Result<Vec<f32>, CodecError> {
    let t = st
        .tensor(name)
        .map_err(|_| CodecError::MissingTensor(name.to_owned()))?;
    if t.dtype() != Dtype::F32 || t.shape() != shape {
        return Err(CodecError::Shape(format!(
            "{name}: {:?} {:?}, expected F32 {shape:?}",
            t.dtype(),
            t.shape()
        )));
    }
    Ok(t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

/// Serializes named F32 tensors and metadata to safetensors bytes.
pub(super) fn write_f32(
    tensors: &[(String, Vec<usize>, Vec<u8>)],
    meta: HashMap<String, String>,
) -> Result<Vec<u8>, CodecError> {
    let views = tensors
        .iter()
        .map(|(n, s, d)| {
            Ok((
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), d).map_err(file_err)?,
            ))
        })
        .collect::<Result<Vec<_>, CodecError>>()?;
    safetensors::serialize(views, Some(meta)).map_err(file_err)
}

/// Little-endian bytes of `data`, as a tensor holds them.
pub(super) fn f32_bytes(data: &[f32]) -> Vec<u8> {
    data.iter().flat_map(|x| x.to_le_bytes()).collect()
}

pub(super) fn file_err(e: impl std::fmt::Display) -> CodecError {
    CodecError::File(e.to_string())
}
