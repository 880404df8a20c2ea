//! The scripted expert, one library for every place that needs it: policy-proc acts with it
//! (collection, the expert rows), env-bridge labels every state with it (DAgger) and looks
//! ahead with it on a fork of the world (the oracle).

mod expert;
mod grid;

pub use expert::{Expert, ExpertConfig};
