//! The policy plugins.

pub mod expert;
mod grid;
pub mod random;

pub use expert::{Expert, ExpertConfig};
pub use random::RandomPolicy;
