//! Offscreen rendering of the simulated G1 (EGL; Mesa's llvmpipe works without a GPU).
