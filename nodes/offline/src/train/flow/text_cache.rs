//! The frozen text encoder's outputs for every training phrasing, computed once per run
//! (with leave-one-word-out variants for token dropout).

use candle_core::Tensor;

use crate::phrases::{phrasings, training_phrasings, PhraseSets, Split};
use daji_flow::text::TextEncoder;

/// H_text of every phrasing of every behaviour, encoded once (the encoder is frozen).
pub struct TextCache {
    /// Per behaviour (dataset order), per phrasing.
    pub h: Vec<Vec<Tensor>>,
    /// Per behaviour, per phrasing: its leave-one-word-out variants (empty unless asked
    /// for with [`TextCache::with_word_variants`], and for phrasings under 3 words).
    pub variants: Vec<Vec<Vec<Tensor>>>,
}

/// `phrasing` with each of its words left out in turn (phrasings under 3 words: none).
pub fn leave_one_word_out(phrasing: &str) -> Vec<String> {
    let words: Vec<&str> = phrasing.split_whitespace().collect();
    if words.len() < 3 {
        return Vec::new();
    }
    (0..words.len())
        .map(|i| {
            words
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, w)| *w)
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect()
}

impl TextCache {
    /// The phrasings of `split`; the training split's from `sets`.
    pub fn new(
        enc: &mut dyn TextEncoder,
        behaviours: &[String],
        split: Split,
        sets: PhraseSets,
    ) -> anyhow::Result<Self> {
        let mut h = Vec::new();
        for b in behaviours {
            let p = match split {
                Split::Train => training_phrasings(b, sets),
                Split::Development | Split::Validation | Split::Test => {
                    phrasings(b, split).to_vec()
                }
            };
            anyhow::ensure!(!p.is_empty(), "behaviour {b} has no phrasings");
            h.push(
                p.iter()
                    .map(|t| enc.encode(t))
                    .collect::<anyhow::Result<_>>()?,
            );
        }
        Ok(Self {
            variants: vec![Vec::new(); h.len()],
            h,
        })
    }

    /// Also encodes every phrasing's leave-one-word-out variants (word dropout).
    pub fn with_word_variants(
        mut self,
        enc: &mut dyn TextEncoder,
        behaviours: &[String],
        sets: PhraseSets,
    ) -> anyhow::Result<Self> {
        self.variants = behaviours
            .iter()
            .map(|b| {
                training_phrasings(b, sets)
                    .iter()
                    .map(|p| {
                        leave_one_word_out(p)
                            .iter()
                            .map(|v| enc.encode(v))
                            .collect::<anyhow::Result<Vec<_>>>()
                    })
                    .collect::<anyhow::Result<Vec<_>>>()
            })
            .collect::<anyhow::Result<_>>()?;
        Ok(self)
    }
}

/// What a training sample hides of its phrasing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TextDrop {
    None,
    /// The null text everywhere (classifier-free guidance's ∅).
    Text,
    /// The null text's tokens in the cross-attention, the phrasing in the pooled text.
    Tokens,
}
