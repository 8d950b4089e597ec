//! Training DAJI's models on this machine's CPU, in Rust, with the runtime's own simulator,
//! observation builder, action post-processing and networks (no second implementation).
//!
//! - [`act`]: DAJI-Act by student-driven in-loop distillation from the composite teacher
//!   (paper Sec. 3.2, Stage 2), `daji train act`.
//! - [`extract`]: E_ref mean latents over the reference of every behaviour, the dataset of
//!   DAJI-Flow, `daji train extract`.

pub mod act;
pub mod adam;
pub mod extract;

/// A seed for item `k` of stream `stream` of a run seeded `seed` (episodes, batches).
pub fn derive_seed(seed: u64, stream: u64, k: u64) -> u64 {
    let mut r = daji_sim::Rng::new(
        seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03),
    );
    r.next_u64()
}

/// "1 h 02 min" / "3 min 05 s".
pub fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{} h {:02} min", s / 3600, (s % 3600) / 60)
    } else {
        format!("{} min {:02} s", s / 60, s % 60)
    }
}
