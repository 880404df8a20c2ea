//! coi's runtime: everything one `coi run` does, as a library.
//!
//! [`run`] takes a [`TaskFile`] with its [`RunOptions`] and returns a typed [`RunReport`]:
//! it opens the supervisor's ports, starts env-bridge, policy-proc and imaginator-proc as
//! child processes, publishes the instruction schedule, restarts what dies under the task's
//! restart policy and writes the results. The experiments (`coi-experiments`) are sessions of
//! this one entry point; the `coi` binary is a thin CLI over both.

pub mod chain_view;
pub mod draw;
pub mod error;
pub mod live_view;
pub mod results;
pub mod schedule;
pub mod session;
pub mod stalls;
pub mod supervisor;
pub mod task;
pub mod two_hosts;

pub use error::{RunError, TaskError};
pub use session::{RunOptions, RunReport, run};
pub use task::TaskFile;
