//! The policy plugins.

pub mod expert;
mod grid;
pub mod learned;
pub mod perturbed;
pub mod random;

pub use expert::{Expert, ExpertConfig};
pub use learned::{Learned, LearnedConfig};
pub use perturbed::Perturbed;
pub use random::RandomPolicy;
