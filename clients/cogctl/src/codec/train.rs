//! `cogctl codec train`: trains a feature codec with candle on the CPU.
//!
//! The model is the paper's encoder D→256→256→128→64→32→16→k with
//! BatchNorm1d + ReLU after each hidden layer, and a wider decoder
//! k→256→256→256→D (the paper's k→8→16→…→256→D is available by flag) with
//! ReLU between layers; input, code and output L2-normalised, the code
//! quantized to int8 inside the loop (straight-through gradient), so training
//! sees exactly what the wire carries.
//!
//! Loss = L2 + (1 − cos) between input and reconstruction (the paper's), plus
//! `kl_weight` · KL(softmax(f·Vᵀ/τ) ‖ softmax(f̂·Vᵀ/τ)) over the label
//! vocabulary V (keeps the raw feature's ranking), plus `ce_weight` · the
//! cross-entropy of the true class under softmax(f̂·Vᵀ/τ) (pulls the decoded
//! feature toward its class's name).

use std::time::Instant;

use anyhow::{Context, bail};
use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::{BatchNorm, Linear, Module, ModuleT, Optimizer, ParamsAdamW};
use clap::{Args, ValueEnum};
use cograph_core::codec::{BatchNormWeights, CodecWeights, LinearWeights};
use cograph_core::codec_eval::is_held_out;
use cograph_core::table::{Domain, EmbeddingTable, RowKind};
use indicatif::{ProgressBar, ProgressStyle};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

/// Which classes a codec is trained on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainDomain {
    /// Indoor classes only (the paper's domain encoder).
    Indoor,
    /// Other-domain classes only (the paper's specialised encoder).
    Other,
    /// Every class.
    General,
}

/// What `cogctl codec train` makes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainKind {
    /// A learned k-number code (encoder and decoder MLPs, candle).
    Learned,
    /// The basis of the transform tiers of a ladder (closed form).
    Transform,
}

/// Options of `cogctl codec train`.
#[derive(Args, Clone, Debug, Serialize)]
pub struct TrainConfig {
    /// Codec id written into the file, e.g. minilm-indoor-k3.
    #[arg(long)]
    pub id: String,
    /// Classes to train on.
    #[arg(long, value_enum, default_value_t = TrainDomain::Indoor)]
    pub domain: TrainDomain,
    /// Code length k.
    #[arg(long, default_value_t = 3)]
    pub code_len: usize,
    /// Hidden widths of the encoder; the decoder mirrors them (plus 8 before k).
    #[arg(long, value_delimiter = ',', default_value = "256,256,128,64,32,16")]
    pub encoder_widths: Vec<usize>,
    /// Hidden widths of the decoder. The paper's 8,16,32,64,128,256,256 chain
    /// starves the decoder: 3 numbers cannot fan out through 8 ReLUs into 155
    /// distinct class regions (held-out indoor decoded top-5 0.50 against
    /// 0.80 with 256,256,256 at equal epochs; README).
    #[arg(long, value_delimiter = ',', default_value = "256,256,256")]
    pub decoder_widths: Vec<usize>,
    /// Passes over the training rows.
    #[arg(long, default_value_t = 600)]
    pub epochs: usize,
    /// Rows per step.
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// Peak learning rate of Adam (cosine decay to 1/20 of it).
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// Temperature τ of the retrieval terms.
    #[arg(long, default_value_t = 0.03)]
    pub tau: f64,
    /// Weight of the KL retrieval term (0 gives the paper's loss alone, with ce_weight 0).
    #[arg(long, default_value_t = 0.3)]
    pub kl_weight: f64,
    /// Weight of the true-class cross-entropy term.
    #[arg(long, default_value_t = 3.0)]
    pub ce_weight: f64,
    /// Standard deviation of the Gaussian noise added to each input component
    /// before normalising (augmentation: a new view of the same object).
    #[arg(long, default_value_t = 0.02)]
    pub noise: f64,
    /// Probability of mixing a row with another row of its class (augmentation).
    #[arg(long, default_value_t = 0.8)]
    pub mix: f64,
    /// Probability of adding a little of a row of another class (augmentation:
    /// captions mention neighbouring objects, "a sofa next to a clock").
    #[arg(long, default_value_t = 0.7)]
    pub distract: f64,
    /// Train on held-out descriptions too (for a final codec; its evaluation
    /// is then no longer on unseen rows).
    #[arg(long)]
    pub use_held_out: bool,
    /// RNG seed for initialisation, shuffling and augmentation.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

const BN_EPS: f64 = 1e-5;

/// The rows a codec of `cfg` trains on: its domain's, held-out
/// descriptions left out unless `use_held_out`. Learned codecs and
/// transform bases alike.
pub fn training_rows(table: &EmbeddingTable, cfg: &TrainConfig) -> Vec<usize> {
    let in_domain = |class: usize| match cfg.domain {
        TrainDomain::General => true,
        TrainDomain::Indoor => table.classes[class].domain == Domain::Indoor,
        TrainDomain::Other => table.classes[class].domain == Domain::Other,
    };
    (0..table.rows.len())
        .filter(|&i| {
            let r = &table.rows[i];
            in_domain(r.class)
                && (cfg.use_held_out || r.kind != RowKind::Description || !is_held_out(&r.text))
        })
        .collect()
}

/// Trains a codec on `table` and returns its weights.
pub fn train(table: &EmbeddingTable, cfg: &TrainConfig) -> anyhow::Result<CodecWeights> {
    if cfg.code_len == 0 || cfg.batch < 2 || cfg.epochs == 0 {
        bail!("code length must be ≥ 1, batch ≥ 2, epochs ≥ 1");
    }
    let started = Instant::now();
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let d = table.dim;

    let train_rows = training_rows(table, cfg);
    if train_rows.len() < cfg.batch {
        bail!(
            "only {} training rows for a batch of {}",
            train_rows.len(),
            cfg.batch
        );
    }
    // Rows of each class, for mixing augmentation.
    let mut class_rows = vec![Vec::new(); table.classes.len()];
    for &i in &train_rows {
        class_rows[table.rows[i].class].push(i);
    }
    // V: the embedding of every class name; the target index of a row is its class's.
    let name_rows = table.name_rows();
    let mut vocab_labels = Vec::new();
    let mut vocab = Vec::new();
    let mut class_to_vocab = vec![None; table.classes.len()];
    for (class, r) in name_rows.iter().enumerate() {
        if let Some(r) = r {
            class_to_vocab[class] = Some(vocab_labels.len() as u32);
            vocab_labels.push(table.classes[class].name.clone());
            vocab.extend_from_slice(table.embedding(*r));
        }
    }
    let v = Tensor::from_vec(vocab.clone(), (vocab_labels.len(), d), &dev)?;
    let vt = v.t()?.contiguous()?;

    let model = Model::new(d, cfg, &mut rng, &dev)?;
    let mut opt = candle_nn::AdamW::new(
        model.vars.clone(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let steps_per_epoch = train_rows.len() / cfg.batch;
    let total_steps = cfg.epochs * steps_per_epoch;
    let bar = ProgressBar::new(cfg.epochs as u64).with_style(
        ProgressStyle::with_template(
            "{prefix} {bar:40} {pos}/{len} epochs {elapsed}/{duration} {msg}",
        )
        .context("progress template")?,
    );
    bar.set_prefix(cfg.id.clone());
    let noise = Normal::new(0.0, cfg.noise.max(0.0)).context("noise")?;
    let mut order = train_rows.clone();
    let mut step = 0usize;
    let mut last_loss = f32::NAN;
    let mut epoch_loss = None;
    for _epoch in 0..cfg.epochs {
        order.shuffle(&mut rng);
        // Whole batches only: BatchNorm statistics of a tiny last batch are noise.
        for chunk in order.chunks_exact(cfg.batch) {
            let progress = step as f64 / total_steps as f64;
            opt.set_learning_rate(
                cfg.lr * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())),
            );
            let mut x = Vec::with_capacity(chunk.len() * d);
            let mut targets = Vec::with_capacity(chunk.len());
            for &i in chunk {
                let class = table.rows[i].class;
                let mut f = table.embedding(i).to_vec();
                if rng.random::<f64>() < cfg.mix {
                    let peers = &class_rows[class];
                    let j = peers[rng.random_range(0..peers.len())];
                    let lambda: f32 = rng.random_range(0.5..1.0);
                    for (a, b) in f.iter_mut().zip(table.embedding(j)) {
                        *a = lambda * *a + (1.0 - lambda) * b;
                    }
                }
                if rng.random::<f64>() < cfg.distract {
                    let j = train_rows[rng.random_range(0..train_rows.len())];
                    let beta: f32 = rng.random_range(0.0..0.4);
                    for (a, b) in f.iter_mut().zip(table.embedding(j)) {
                        *a += beta * b;
                    }
                }
                if cfg.noise > 0.0 {
                    f.iter_mut()
                        .for_each(|a| *a += noise.sample(&mut rng) as f32);
                }
                cograph_core::vector::normalize(&mut f);
                x.extend_from_slice(&f);
                targets.push(class_to_vocab[class].unwrap_or(0));
            }
            let x = Tensor::from_vec(x, (chunk.len(), d), &dev)?;
            let targets = Tensor::from_vec(targets, chunk.len(), &dev)?;
            let recon = model.forward(&x, true)?;
            let loss = loss(&x, &recon, &vt, &targets, cfg)?;
            opt.backward_step(&loss)?;
            step += 1;
            epoch_loss = Some(loss);
        }
        if let Some(l) = epoch_loss.take() {
            last_loss = l.to_scalar::<f32>()?;
        }
        bar.set_message(format!("loss {last_loss:.4}"));
        bar.inc(1);
    }
    bar.finish();

    let training = serde_json::json!({
        "config": cfg,
        "trainer": "cogctl codec train (candle, CPU)",
        "rows": train_rows.len(),
        "held_out_rule": "descriptions with crc32(text) % 4 == 0 are not trained on",
        "final_loss": last_loss,
        "seconds": started.elapsed().as_secs_f64(),
    });
    model.export(&cfg.id, training, vocab_labels, vocab)
}

fn normalize(x: &Tensor) -> candle_core::Result<Tensor> {
    x.broadcast_div(&(x.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?)
}

fn loss(
    x: &Tensor,
    recon: &Tensor,
    vt: &Tensor,
    targets: &Tensor,
    cfg: &TrainConfig,
) -> candle_core::Result<Tensor> {
    // Both are unit vectors, so cos = x·x̂ and ‖x − x̂‖² = 2 − 2cos; keep the
    // paper's two terms literally anyway, so the baseline is its loss.
    let l2 = (x - recon)?.sqr()?.sum(1)?.mean(0)?;
    let cos = (x * recon)?.sum(1)?.mean(0)?;
    let mut total = (l2 + (1.0 - cos)?)?;
    if cfg.kl_weight > 0.0 || cfg.ce_weight > 0.0 {
        let log_q = candle_nn::ops::log_softmax(&(recon.matmul(vt)? / cfg.tau)?, D::Minus1)?;
        if cfg.kl_weight > 0.0 {
            let log_p = candle_nn::ops::log_softmax(&(x.matmul(vt)? / cfg.tau)?, D::Minus1)?;
            let kl = (log_p.exp()? * (&log_p - &log_q)?)?.sum(1)?.mean(0)?;
            total = (total + (kl * cfg.kl_weight)?)?;
        }
        if cfg.ce_weight > 0.0 {
            let ce = candle_nn::loss::nll(&log_q, targets)?;
            total = (total + (ce * cfg.ce_weight)?)?;
        }
    }
    Ok(total)
}

/// The trainable codec.
struct Model {
    encoder: Vec<(Linear, Option<BatchNorm>)>,
    decoder: Vec<Linear>,
    vars: Vec<Var>,
}

impl Model {
    fn new(
        d: usize,
        cfg: &TrainConfig,
        rng: &mut ChaCha8Rng,
        dev: &Device,
    ) -> anyhow::Result<Self> {
        let mut vars = Vec::new();
        // PyTorch's default init: U(−1/√in, 1/√in) for weight and bias.
        let mut linear = |inp: usize, out: usize, vars: &mut Vec<Var>| -> anyhow::Result<Linear> {
            let bound = 1.0 / (inp as f32).sqrt();
            let w: Vec<f32> = (0..inp * out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let b: Vec<f32> = (0..out).map(|_| rng.random_range(-bound..bound)).collect();
            let w = Var::from_tensor(&Tensor::from_vec(w, (out, inp), dev)?)?;
            let b = Var::from_tensor(&Tensor::from_vec(b, out, dev)?)?;
            let l = Linear::new(w.as_tensor().clone(), Some(b.as_tensor().clone()));
            vars.push(w);
            vars.push(b);
            Ok(l)
        };
        let mut encoder = Vec::new();
        let mut width = d;
        for &h in &cfg.encoder_widths {
            let l = linear(width, h, &mut vars)?;
            let gamma = Var::ones(h, DType::F32, dev)?;
            let beta = Var::zeros(h, DType::F32, dev)?;
            let bn = BatchNorm::new(
                h,
                Tensor::zeros(h, DType::F32, dev)?,
                Tensor::ones(h, DType::F32, dev)?,
                gamma.as_tensor().clone(),
                beta.as_tensor().clone(),
                BN_EPS,
            )?;
            vars.push(gamma);
            vars.push(beta);
            encoder.push((l, Some(bn)));
            width = h;
        }
        encoder.push((linear(width, cfg.code_len, &mut vars)?, None));
        let mut decoder = Vec::new();
        width = cfg.code_len;
        for &h in cfg.decoder_widths.iter().chain(std::iter::once(&d)) {
            decoder.push(linear(width, h, &mut vars)?);
            width = h;
        }
        Ok(Self {
            encoder,
            decoder,
            vars,
        })
    }

    /// Input (unit rows) → reconstruction (unit rows), through the int8 code.
    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        for (l, bn) in &self.encoder {
            h = l.forward(&h)?;
            if let Some(bn) = bn {
                h = bn.forward_t(&h, train)?.relu()?;
            }
        }
        let code = normalize(&h)?;
        // Straight-through int8 quantization: forward sees round(c·127)/127,
        // the gradient flows as if it were the identity.
        let q = ((&code * 127.0)?.round()? / 127.0)?;
        let mut h = (&code + (q - &code)?.detach())?;
        let n = self.decoder.len();
        for (i, l) in self.decoder.iter().enumerate() {
            h = l.forward(&h)?;
            if i + 1 < n {
                h = h.relu()?;
            }
        }
        normalize(&h)
    }

    fn export(
        &self,
        id: &str,
        training: serde_json::Value,
        vocabulary_labels: Vec<String>,
        vocabulary: Vec<f32>,
    ) -> anyhow::Result<CodecWeights> {
        let lin = |l: &Linear| -> anyhow::Result<LinearWeights> {
            let (outputs, inputs) = l.weight().dims2()?;
            Ok(LinearWeights {
                inputs,
                outputs,
                weight: l.weight().flatten_all()?.to_vec1()?,
                bias: l.bias().context("linear without bias")?.to_vec1()?,
            })
        };
        let encoder = self
            .encoder
            .iter()
            .map(|(l, bn)| {
                let bn = bn
                    .as_ref()
                    .map(|bn| -> anyhow::Result<BatchNormWeights> {
                        let (g, b) = bn.weight_and_bias().context("batch norm without affine")?;
                        Ok(BatchNormWeights {
                            gamma: g.to_vec1()?,
                            beta: b.to_vec1()?,
                            mean: bn.running_mean().to_vec1()?,
                            var: bn.running_var().to_vec1()?,
                        })
                    })
                    .transpose()?;
                Ok((lin(l)?, bn))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let decoder = self
            .decoder
            .iter()
            .map(lin)
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(CodecWeights {
            id: id.to_owned(),
            training,
            bn_eps: BN_EPS as f32,
            encoder,
            decoder,
            vocabulary_labels,
            vocabulary,
        })
    }
}
