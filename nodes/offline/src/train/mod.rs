//! Training DAJI's models on this machine's CPU, in Rust, with the runtime's own simulator,
//! observation builder, action post-processing and networks (no second implementation).
//!
//! - [`act`]: DAJI-Act by student-driven in-loop distillation from the composite teacher
//!   (paper Sec. 3.2, Stage 2), `daji train act`.
//! - [`flow`]: DAJI-Flow by flow matching with scheduled self-conditioning, `daji train flow`.
//! - [`extract`]: E_ref mean latents over the reference of every behaviour, the dataset of
//!   DAJI-Flow, `daji train extract`.

pub mod act;
pub mod adam;
pub mod extract;
pub mod flow;
pub mod probe;

/// A seed for item `k` of stream `stream` of a run seeded `seed` (episodes, batches).
pub fn derive_seed(seed: u64, stream: u64, k: u64) -> u64 {
    let mut r = daji_msgs::Rng::new(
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

/// Keeps freed memory in the process instead of returning it to the kernel: training frees
/// and reallocates the same large activation buffers every step, and with glibc's defaults
/// each is a fresh mmap whose pages fault and are zeroed again (a quarter of a Flow step).
pub fn keep_freed_memory() {
    // glibc's M_TRIM_THRESHOLD (-1), M_TOP_PAD (-2), M_MMAP_THRESHOLD (-3; 32 MiB is its maximum).
    unsafe {
        libc::mallopt(-3, 32 << 20);
        libc::mallopt(-1, i32::MAX);
        libc::mallopt(-2, 256 << 20);
    }
}
