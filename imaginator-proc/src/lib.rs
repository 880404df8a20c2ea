//! imaginator-proc: runs one imagination at a time on the newest frame and instruction, at
//! most every k frames (or back to back in continuous mode), and publishes `Imagination` +
//! `Goal`. Acting never waits for it.

pub mod baselines;
pub mod coi;
pub mod delay;
pub mod latent_diffusion;
pub mod proc;
pub mod producer;
pub mod slowed;

pub use producer::{FrameImaginator, Output, ProduceError, Producer};
