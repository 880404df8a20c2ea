//! The shared-memory contract of coi.
//!
//! Every process of a deployment (`env-bridge`, `policy-proc`, `imaginator-proc`, the `coi`
//! supervisor) exchanges the fixed-size `#[repr(C)]` payloads of [`payload`] over iceoryx2
//! publish-subscribe services, each paired with an event service of the same name so that
//! receivers sleep in a WaitSet instead of polling. [`Deployment`] is the one way every process
//! opens its node and ports, so that all services of one run live under one iceoryx2 prefix.

pub mod clock;
pub mod config;
mod deployment;
pub mod exit;
mod heartbeat;
mod inbox;
pub mod payload;
mod ports;
pub mod python_env;
mod registry;
mod topic;
mod worker;

pub use deployment::{DEPLOYMENT_ENV, Deployment, DeploymentError, Role};
pub use heartbeat::{Counters, Heartbeat};
pub use inbox::InstructionInbox;
pub use ports::{PortError, Receiver, Sender, WakeNotifier};
pub use python_env::{PythonEnv, SETUP_COMMAND, VENV_ENV};
pub use registry::{Registration, StillAlive, Swept, sweep_stale_deployments};
pub use topic::{FRAME_DUE, Topic};
pub use worker::{WaitError, Wake, Wakes, Worker};

/// Re-exported so that processes use the same iceoryx2 as the contract.
pub use iceoryx2;
