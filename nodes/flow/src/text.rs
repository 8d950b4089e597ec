//! Text encoders: instruction → token features H_text [L, d_text]. Chosen by the Flow model's
//! manifest (`[text]`); adding one (the paper's Qwen3-VL-4B text tower, 2560-d) is a new
//! [`TextEncoder`] impl and a [`TextSpec`] variant, nothing else changes. DAJI-Flow encodes
//! each instruction once and caches the result until the next one.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use tokenizers::Tokenizer;

use super::bert::{Bert, Config};
use super::model::TextSpec;

pub trait TextEncoder {
    fn name(&self) -> String;
    fn d_text(&self) -> usize;
    /// Token-level features [L, d_text] of `text` (L ≥ 1).
    fn encode(&mut self, text: &str) -> anyhow::Result<Tensor>;
}

/// all-MiniLM-L6-v2 (6-layer BERT, 384-d): the last hidden states of every token, [CLS] and
/// [SEP] included, of the first `max_tokens` tokens.
pub struct MiniLm {
    model: Bert,
    tokenizer: Tokenizer,
    max_tokens: usize,
    /// [`TextSpec::Minilm`]'s `pad_to`.
    pad_to: Option<usize>,
    d: usize,
    device: Device,
}

impl MiniLm {
    pub fn load(dir: &Path, max_tokens: usize) -> anyhow::Result<Self> {
        let ctx = |what: &str| format!("{}: {what}", dir.display());
        let cfg_text = std::fs::read_to_string(dir.join("config.json"))
            .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("config.json")))?;
        let cfg: Config = serde_json::from_str(&cfg_text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("config.json")))?;
        cfg.check()
            .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("config.json")))?;
        let d = cfg.hidden_size;
        let mut tokenizer = Tokenizer::from_file(dir.join("tokenizer.json"))
            .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("tokenizer.json")))?;
        // The shipped tokenizer.json pads every input to 128 [PAD] tokens (and truncates at
        // 128): without an attention mask the model would read those pads as text, and the
        // features of all instructions would look alike. `encode` cuts to max_tokens itself.
        tokenizer.with_padding(None);
        tokenizer
            .with_truncation(None)
            .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("tokenizer.json")))?;
        let device = Device::Cpu;
        let vb = unsafe {
            VarBuilder::from_mmaped_safetensors(
                &[dir.join("model.safetensors")],
                DType::F32,
                &device,
            )
        }
        .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("model.safetensors")))?;
        let model = Bert::load(vb, &cfg)
            .map_err(|e| anyhow::anyhow!("{}: {e}", ctx("model.safetensors")))?;
        Ok(Self {
            model,
            tokenizer,
            max_tokens: max_tokens.max(2),
            pad_to: None,
            d,
            device,
        })
    }

    /// With [`TextSpec::Minilm`]'s `pad_to`.
    pub fn padded_to(mut self, pad_to: Option<usize>) -> Self {
        self.pad_to = pad_to;
        self
    }
}

impl TextEncoder for MiniLm {
    fn name(&self) -> String {
        "all-MiniLM-L6-v2".into()
    }
    fn d_text(&self) -> usize {
        self.d
    }
    fn encode(&mut self, text: &str) -> anyhow::Result<Tensor> {
        let enc = self
            .tokenizer
            .encode(text, true)
            .map_err(|e| anyhow::anyhow!("tokenizer: {e}"))?;
        let mut ids: Vec<u32> = enc.get_ids().to_vec();
        if let Some(n) = self.pad_to {
            ids.resize(ids.len().max(n), 0); // [PAD]
        }
        if ids.len() > self.max_tokens {
            // Keep [CLS] … and the final [SEP].
            let sep = *ids.last().unwrap();
            ids.truncate(self.max_tokens - 1);
            ids.push(sep);
        }
        let n = ids.len();
        let input = Tensor::from_vec(ids, (1, n), &self.device)?;
        let h = self.model.forward(&input)?;
        Ok(h.squeeze(0)?)
    }
}

/// Deterministic features of hashed, lower-cased words (one token per word plus a start
/// token): for timing presets whose real encoder is not installed. Not a language model.
pub struct HashedWords {
    d: usize,
}

impl TextEncoder for HashedWords {
    fn name(&self) -> String {
        format!("hashed words ({}-d, no semantics)", self.d)
    }
    fn d_text(&self) -> usize {
        self.d
    }
    fn encode(&mut self, text: &str) -> anyhow::Result<Tensor> {
        let words: Vec<String> = std::iter::once("<s>".to_string())
            .chain(text.split_whitespace().map(|w| w.to_lowercase()))
            .collect();
        let mut v = Vec::with_capacity(words.len() * self.d);
        for w in &words {
            let mut h = 0xcbf2_9ce4_8422_2325u64;
            for b in w.bytes() {
                h = (h ^ b as u64).wrapping_mul(0x1000_0000_01b3);
            }
            let mut rng = daji_msgs::Rng::new(h);
            v.extend((0..self.d).map(|_| rng.gaussian() as f32));
        }
        Ok(Tensor::from_vec(v, (words.len(), self.d), &Device::Cpu)?)
    }
}

/// The encoder a manifest names; paths relative to `base` (the manifest's folder).
pub fn load(spec: &TextSpec, base: &Path) -> anyhow::Result<Box<dyn TextEncoder>> {
    Ok(match spec {
        TextSpec::Minilm {
            dir,
            max_tokens,
            pad_to,
        } => Box::new(MiniLm::load(&base.join(dir), *max_tokens)?.padded_to(*pad_to)),
        TextSpec::HashedWords { d_text } => Box::new(HashedWords { d: *d_text }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bert_config_this_encoder_would_misrun_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("daji-bert-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = r#"{"vocab_size": 10, "hidden_size": 8, "num_hidden_layers": 1,
            "num_attention_heads": 3, "intermediate_size": 16, "hidden_act": "gelu",
            "max_position_embeddings": 16, "type_vocab_size": 2, "layer_norm_eps": 1e-12}"#;
        for (bad, what) in [
            (cfg.replace("\"gelu\"", "\"relu\""), "hidden_act \"relu\""),
            (cfg.to_string(), "not a multiple of num_attention_heads 3"),
        ] {
            std::fs::write(dir.join("config.json"), bad).unwrap();
            let err = MiniLm::load(&dir, 16).err().unwrap().to_string();
            assert!(err.contains("config.json") && err.contains(what), "{err}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn hashed_words_are_deterministic_per_word() {
        let mut e = HashedWords { d: 8 };
        let a = e.encode("Walk forward").unwrap().to_vec2::<f32>().unwrap();
        let b = e.encode("walk  FORWARD").unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 3);
        let c = e.encode("walk back").unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(a[1], c[1]);
        assert_ne!(a[2], c[2]);
    }
}
