//! coi's learned models, for inference in Rust with candle.
//!
//! One model per file; each has a plain serde `Config` and `load(vb, &cfg)`, with `vb.pp(..)`
//! paths that mirror the checkpoint keys written by the PyTorch module that trains it
//! (`training/coi_training/`). [`weights`] opens a checkpoint and refuses a bad one (missing,
//! truncated, wrong shapes, non-finite values) with an error naming the file and the tensor.

pub mod imaginator;
pub mod memory;
pub mod policy_net;
pub mod text_encoder;
pub mod text_prior;
pub mod tiles;
pub mod weights;

pub use imaginator::{Decoding, Imaginator, ImaginatorConfig, Imagined};
pub use memory::Memory;
pub use policy_net::{PolicyNet, PolicyNetConfig};
pub use text_encoder::{TEXT_DIM, TextEncoder};
pub use text_prior::{TextPrior, TextPriorConfig};
pub use tiles::{Lighting, Tokenizer};
pub use weights::{Checkpoint, WeightsError};
