//! The policy plugins.

mod expert;
pub mod learned;
pub mod perturbed;
pub mod random;

pub use learned::{Learned, LearnedConfig};
pub use perturbed::Perturbed;
pub use random::RandomPolicy;
