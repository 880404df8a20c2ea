//! The policy plugins.

pub mod expert;
mod grid;
pub mod perturbed;
pub mod random;

pub use expert::{Expert, ExpertConfig};
pub use perturbed::Perturbed;
pub use random::RandomPolicy;
