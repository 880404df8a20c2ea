//! coi's learned models, for inference in Rust with candle.
//!
//! One model per file; each has a plain serde `Config` and `load(vb, &cfg)`, with `vb.pp(..)`
//! paths that mirror the checkpoint keys written by the PyTorch module that trains it
//! (`training/coi_training/`). [`weights`] opens a checkpoint and refuses a bad one (missing,
//! truncated, wrong shapes, non-finite values) with an error naming the file and the tensor.

pub mod goal_generator;
pub mod imaginator;
pub mod latent_diffusion;
pub mod memory;
pub mod policy_net;
pub mod text_encoder;
pub mod text_prior;
pub mod tiles;
pub mod weights;

pub use goal_generator::{GoalGenerator, GoalGeneratorConfig};
pub use imaginator::{Decoding, Imaginator, ImaginatorConfig, Imagined, TextConditioning};
pub use latent_diffusion::{LatentDiffusion, LatentDiffusionConfig, Sampling};
pub use memory::Memory;
pub use policy_net::{PolicyNet, PolicyNetConfig};
pub use text_encoder::{TEXT_DIM, TextEncoder};
pub use text_prior::{TextPrior, TextPriorConfig};
pub use tiles::{Lighting, Tokenizer};
pub use weights::{Checkpoint, WeightsError};

pub use coi_protocol::config::DEFAULT_THREADS;

/// Sets the threads candle's CPU kernels use in this process (candle reads `RAYON_NUM_THREADS`
/// at every call).
///
/// # Safety
/// Changes the process environment: call it in `main` before any other thread exists.
pub unsafe fn set_cpu_threads(threads: usize) {
    // SAFETY: the caller guarantees no other thread reads or writes the environment.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", threads.max(1).to_string()) }
}
