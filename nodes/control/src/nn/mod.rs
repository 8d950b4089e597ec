//! Dense-network kernels for batch-1, real-time inference on the robot's CPU.
//!
//! DAJI-Act runs ~3 M multiply-adds per control tick; framework engines spend more than that
//! in per-operator overhead at batch 1 (see `daji bench act`). These kernels keep weights
//! input-major (`wt[i][o]`), so y = b + Σᵢ xᵢ·wt[i] is a sequence of contiguous
//! multiply-adds over the outputs that the compiler vectorises, with no horizontal sums; a
//! two-input variant reads the weights once for two vectors. AVX-512 and AVX2+FMA+F16C code
//! paths (each with f32 or f16 weights) are chosen at run time, with a portable fallback.
//!
//! Files use PyTorch's conventions (`weight` is `[out, in]`, `bias` is `[out]`) in
//! safetensors, so checkpoints move between this code, numpy and PyTorch unchanged.

mod activations;
mod half;
mod linear;
mod weights;

pub use activations::{elu, exp_fast, gelu_tanh_fast, layer_norm, silu, silu_fast, softmax_rows};
pub use half::{f16_to_f32, f32_to_f16};
pub use linear::{kernel_name, supported_kernels, Linear};
pub use weights::{check_shapes, read_shapes, TensorWriter, Tensors, WeightsError};
