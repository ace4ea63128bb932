//! [`TextEncoder`]: text → a unit 384-d embedding, as sentence-transformers
//! computes it (BERT, mean pooling over the attention mask, L2 norm).

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::bert::{BertModel, Config};
use tokenizers::Tokenizer;

/// Why the text model cannot load or run.
#[derive(Debug, thiserror::Error)]
pub enum TextError {
    /// A model file is missing or unreadable.
    #[error("{0}")]
    Files(String),
    /// The model failed to run.
    #[error("text encoder: {0}")]
    Model(#[from] candle_core::Error),
    /// The tokenizer failed.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
}

/// all-MiniLM-L6-v2 on the CPU.
pub struct TextEncoder {
    tokenizer: Tokenizer,
    model: BertModel,
    dim: usize,
}

impl std::fmt::Debug for TextEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TextEncoder")
            .field("dim", &self.dim)
            .finish()
    }
}

// sentence-transformers' `max_seq_length`, from its sentence_bert_config.json.
fn max_seq_length(path: &Path) -> Result<usize, TextError> {
    let bad = |e: String| TextError::Files(format!("{}: {e}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    v["max_seq_length"]
        .as_u64()
        .filter(|&n| n > 0)
        .map(|n| n as usize)
        .ok_or_else(|| bad("no max_seq_length".into()))
}

impl TextEncoder {
    /// Loads `config.json`, `sentence_bert_config.json`, `tokenizer.json` and
    /// `model.safetensors` from `dir`.
    pub fn load(dir: &Path) -> Result<Self, TextError> {
        let file = |name: &str| {
            let p = dir.join(name);
            if p.is_file() {
                Ok(p)
            } else {
                Err(TextError::Files(format!("{} is missing", p.display())))
            }
        };
        let config_text = std::fs::read_to_string(file("config.json")?)
            .map_err(|e| TextError::Files(format!("config.json: {e}")))?;
        let config: Config = serde_json::from_str(&config_text)
            .map_err(|e| TextError::Files(format!("config.json: {e}")))?;
        let dim: usize = serde_json::from_str::<serde_json::Value>(&config_text)
            .ok()
            .and_then(|v| v["hidden_size"].as_u64())
            .ok_or_else(|| TextError::Files("config.json: no hidden_size".into()))?
            as usize;
        let mut tokenizer = Tokenizer::from_file(file("tokenizer.json")?)
            .map_err(|e| TextError::Tokenizer(e.to_string()))?;
        // One text at a time: no padding.
        tokenizer.with_padding(None);
        // Cut where sentence-transformers cuts (its max_seq_length, 256 for
        // this model), not where tokenizer.json says (128).
        let max_len = max_seq_length(&file("sentence_bert_config.json")?)?;
        tokenizer
            .with_truncation(Some(tokenizers::TruncationParams {
                max_length: max_len,
                ..Default::default()
            }))
            .map_err(|e| TextError::Tokenizer(e.to_string()))?;
        let weights = std::fs::read(file("model.safetensors")?)
            .map_err(|e| TextError::Files(format!("model.safetensors: {e}")))?;
        let vb = VarBuilder::from_buffered_safetensors(weights, DType::F32, &Device::Cpu)?;
        let model = BertModel::load(vb, &config)?;
        Ok(Self {
            tokenizer,
            model,
            dim,
        })
    }

    /// The embedding dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The most word pieces of a text the model reads (the rest is cut).
    pub fn max_pieces(&self) -> usize {
        self.tokenizer
            .get_truncation()
            .map_or(usize::MAX, |t| t.max_length)
    }

    /// How many word pieces `text` is, before any cut.
    pub fn pieces(&self, text: &str) -> Result<usize, TextError> {
        let mut t = self.tokenizer.clone();
        t.with_truncation(None)
            .map_err(|e| TextError::Tokenizer(e.to_string()))?;
        Ok(t.encode(text, true)
            .map_err(|e| TextError::Tokenizer(e.to_string()))?
            .get_ids()
            .len())
    }

    /// The unit embedding of `text`.
    pub fn embed(&self, text: &str) -> Result<Vec<f32>, TextError> {
        let enc = self
            .tokenizer
            .encode(text, true)
            .map_err(|e| TextError::Tokenizer(e.to_string()))?;
        let n = enc.get_ids().len();
        let ids = Tensor::new(enc.get_ids(), &Device::Cpu)?.reshape((1, n))?;
        let types = Tensor::new(enc.get_type_ids(), &Device::Cpu)?.reshape((1, n))?;
        let mask = Tensor::new(enc.get_attention_mask(), &Device::Cpu)?.reshape((1, n))?;
        let hidden = self.model.forward(&ids, &types, Some(&mask))?; // (1, n, dim)
        // Mean over the tokens the mask keeps.
        let m = mask.to_dtype(DType::F32)?.unsqueeze(2)?; // (1, n, 1)
        let summed = hidden.broadcast_mul(&m)?.sum(1)?; // (1, dim)
        let count = m.sum(1)?; // (1, 1)
        let mean = summed.broadcast_div(&count)?.squeeze(0)?;
        let mut v: Vec<f32> = mean.to_vec1()?;
        cograph_core::vector::normalize(&mut v);
        Ok(v)
    }
}
