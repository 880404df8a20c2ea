//! policy-proc: acts on every frame with the newest goal it holds; never waits for the
//! imaginator (unless the synchronous baseline asks it to).

pub mod policies;
pub mod policy;
pub mod proc;

pub use policy::{Decision, Observation, Policy, PolicyError};
