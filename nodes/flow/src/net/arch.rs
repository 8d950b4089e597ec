//! DAJI-Flow's architecture sizes (from the manifest) and the tensor names and shapes they
//! imply.

use serde::{Deserialize, Serialize};

/// Architecture sizes, from the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowArch {
    pub d_z: usize,
    pub chunk_len: usize,
    pub max_obs: usize,
    pub n_query: usize,
    pub d_text: usize,
    pub obs_hidden: usize,
    pub width: usize,
    pub heads: usize,
    pub blocks: usize,
    pub mlp_ratio: usize,
    pub out_hidden: Vec<usize>,
    pub time_dim: usize,
    /// Flow time s ∈ [0, 1] is embedded as sinusoid(time_scale · s) ("timestep buckets").
    pub time_scale: f64,
    pub euler_steps: usize,
    pub ln_eps: f64,
    /// Global text conditioning: the mean of H_text over its tokens (MiniLM's sentence
    /// embedding), RMS-normalised, through an MLP and added to the flow-time embedding that
    /// drives every AdaLN. Not in the paper: with cross-attention alone, 120 history tokens
    /// outvote a few text tokens and the trained network ignores the text. Off in older
    /// manifests.
    #[serde(default)]
    pub text_pool: bool,
}

impl FlowArch {
    /// The paper's preset: DiT-B (16 blocks, width 768, 12 heads), Qwen3-VL-4B text (2560).
    pub fn paper() -> Self {
        Self {
            d_z: 64,
            chunk_len: 15,
            max_obs: 120,
            n_query: 32,
            d_text: 2560,
            obs_hidden: 768,
            width: 768,
            heads: 12,
            blocks: 16,
            mlp_ratio: 4,
            out_hidden: vec![1024, 1024],
            time_dim: 256,
            time_scale: 1000.0,
            euler_steps: 4,
            ln_eps: 1e-6,
            text_pool: false,
        }
    }

    /// Sized to run in real time on 2 CPU cores, with all-MiniLM-L6-v2 text (384).
    pub fn small() -> Self {
        Self {
            d_text: 384,
            obs_hidden: 384,
            width: 256,
            heads: 4,
            blocks: 3,
            out_hidden: vec![256],
            ..Self::paper()
        }
    }

    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "small" => Some(Self::small()),
            _ => None,
        }
    }

    pub fn check(&self) -> std::result::Result<(), String> {
        for (k, v) in [
            ("d_z", self.d_z),
            ("chunk_len", self.chunk_len),
            ("max_obs", self.max_obs),
            ("d_text", self.d_text),
            ("obs_hidden", self.obs_hidden),
            ("width", self.width),
            ("heads", self.heads),
            ("blocks", self.blocks),
            ("mlp_ratio", self.mlp_ratio),
            ("time_dim", self.time_dim),
            ("euler_steps", self.euler_steps),
        ] {
            if v == 0 {
                return Err(format!("arch.{k} must be positive"));
            }
        }
        if !self.width.is_multiple_of(self.heads) {
            return Err(format!(
                "arch.width ({}) must be a multiple of arch.heads ({})",
                self.width, self.heads
            ));
        }
        if !self.time_dim.is_multiple_of(2) {
            return Err("arch.time_dim must be even".into());
        }
        if self.out_hidden.contains(&0) {
            return Err("arch.out_hidden sizes must be positive".into());
        }
        Ok(())
    }
}
