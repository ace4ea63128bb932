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

impl TextEncoder {
    /// Loads `config.json`, `tokenizer.json` and `model.safetensors` from `dir`.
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
