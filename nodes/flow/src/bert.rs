//! A BERT encoder (post-LayerNorm, erf GELU, absolute positions): the forward pass of
//! all-MiniLM-L6-v2, on candle-core/candle-nn. Ours rather than candle-transformers' because
//! that crate (hundreds of models) cost more build time than anything else in daji, for the
//! ~150 lines used here. Inference only, one sequence, no attention mask: DAJI-Flow never pads
//! (its `pad_to` deliberately feeds [PAD] tokens as text, as the trained models saw them).

use candle_core::{Module, Result, Tensor, D};
use candle_nn::{embedding, layer_norm, linear, Embedding, LayerNorm, Linear, VarBuilder};
use serde::Deserialize;

/// The fields of a Hugging Face BERT `config.json` this encoder reads.
#[derive(Debug, Clone, Deserialize)]
pub struct Config {
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub intermediate_size: usize,
    pub hidden_act: String,
    pub max_position_embeddings: usize,
    pub type_vocab_size: usize,
    pub layer_norm_eps: f64,
}

impl Config {
    /// Rejects configurations this encoder would run wrongly rather than fail on.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.hidden_act != "gelu" {
            return Err(format!(
                "hidden_act {:?} is not supported (only \"gelu\", the erf form)",
                self.hidden_act
            ));
        }
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err(format!(
                "hidden_size {} is not a multiple of num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            ));
        }
        Ok(())
    }
}

struct Layer {
    query: Linear,
    key: Linear,
    value: Linear,
    attn_out: Linear,
    attn_norm: LayerNorm,
    inter: Linear,
    out: Linear,
    out_norm: LayerNorm,
}

pub struct Bert {
    word: Embedding,
    position: Embedding,
    token_type: Embedding,
    emb_norm: LayerNorm,
    layers: Vec<Layer>,
    heads: usize,
    max_positions: usize,
}

impl Bert {
    /// Weights under `embeddings.*` and `encoder.layer.N.*` (or the same under `bert.`).
    pub fn load(vb: VarBuilder, cfg: &Config) -> Result<Self> {
        cfg.check().map_err(candle_core::Error::msg)?;
        let vb = if vb.contains_tensor("bert.embeddings.word_embeddings.weight") {
            vb.pp("bert")
        } else {
            vb
        };
        let (d, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        let e = vb.pp("embeddings");
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| {
                let l = vb.pp(format!("encoder.layer.{i}"));
                let a = l.pp("attention");
                Ok(Layer {
                    query: linear(d, d, a.pp("self.query"))?,
                    key: linear(d, d, a.pp("self.key"))?,
                    value: linear(d, d, a.pp("self.value"))?,
                    attn_out: linear(d, d, a.pp("output.dense"))?,
                    attn_norm: layer_norm(d, eps, a.pp("output.LayerNorm"))?,
                    inter: linear(d, cfg.intermediate_size, l.pp("intermediate.dense"))?,
                    out: linear(cfg.intermediate_size, d, l.pp("output.dense"))?,
                    out_norm: layer_norm(d, eps, l.pp("output.LayerNorm"))?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            word: embedding(cfg.vocab_size, d, e.pp("word_embeddings"))?,
            position: embedding(cfg.max_position_embeddings, d, e.pp("position_embeddings"))?,
            token_type: embedding(cfg.type_vocab_size, d, e.pp("token_type_embeddings"))?,
            emb_norm: layer_norm(d, eps, e.pp("LayerNorm"))?,
            layers,
            heads: cfg.num_attention_heads,
            max_positions: cfg.max_position_embeddings,
        })
    }

    /// Last hidden states [1, L, d] of token ids [1, L] (token type 0 throughout).
    pub fn forward(&self, ids: &Tensor) -> Result<Tensor> {
        let (_, n) = ids.dims2()?;
        if n > self.max_positions {
            candle_core::bail!(
                "{n} tokens exceed max_position_embeddings {}",
                self.max_positions
            );
        }
        let positions = Tensor::arange(0u32, n as u32, ids.device())?;
        let x = (self.word.forward(ids)? + self.token_type.forward(&ids.zeros_like()?)?)?
            .broadcast_add(&self.position.forward(&positions)?)?;
        let mut x = self.emb_norm.forward(&x)?;
        for l in &self.layers {
            x = l.forward(&x, self.heads)?;
        }
        Ok(x)
    }
}

impl Layer {
    fn forward(&self, x: &Tensor, heads: usize) -> Result<Tensor> {
        let (b, n, d) = x.dims3()?;
        let dh = d / heads;
        let split = |t: Tensor| t.reshape((b, n, heads, dh))?.transpose(1, 2)?.contiguous();
        let q = split(self.query.forward(x)?)?;
        let k = split(self.key.forward(x)?)?;
        let v = split(self.value.forward(x)?)?;
        let scores = (q.matmul(&k.t()?)? / (dh as f64).sqrt())?;
        let probs = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let ctx = probs
            .matmul(&v)?
            .transpose(1, 2)?
            .contiguous()?
            .flatten_from(D::Minus2)?;
        let a = self
            .attn_norm
            .forward(&(self.attn_out.forward(&ctx)? + x)?)?;
        let h = self.inter.forward(&a)?.gelu_erf()?;
        self.out_norm.forward(&(self.out.forward(&h)? + a)?)
    }
}
