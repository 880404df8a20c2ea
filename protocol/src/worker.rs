//! The wake-up loop every process runs: one WaitSet that wakes on the notifications of its
//! inputs and on the heartbeat period, and ends on SIGINT or SIGTERM. Nothing spins: a process
//! sleeps until one of those comes. A reacting process (policy, imaginator) hands its handler
//! to [`Worker::serve`]; the process that keeps the clock (env-bridge) runs its own schedule in
//! [`Worker::drive`] and sleeps through [`Worker::wait_for`].

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::heartbeat::Heartbeat;

/// An input a worker wakes for: a [`crate::Receiver`] (through its event listener).
pub trait Wakes: SynchronousMultiplexing + Debug {}

impl<T: SynchronousMultiplexing + Debug> Wakes for T {}

/// The WaitSet could not be made, attached to, or waited on.
#[derive(Debug, thiserror::Error)]
#[error("waitset: {0}")]
pub struct WaitError(String);

fn failed(e: impl Debug) -> WaitError {
    WaitError(format!("{e:?}"))
}

/// Why a worker's handler runs, or how a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Once, with the inputs attached and before the first wait (a restarted process takes
    /// what is already there).
    Started,
    /// An input notified, the heartbeat period passed, or the timeout ran out.
    Woken,
    /// A termination signal: finish up and return.
    Stop,
}

/// A process's wake-up loop.
#[derive(Debug)]
pub struct Worker {
    waitset: WaitSet<ipc::Service>,
    tick: Duration,
}

impl Worker {
    /// A worker that wakes on the heartbeat period besides its inputs.
    pub fn new() -> Result<Self, WaitError> {
        Self::ticking(Heartbeat::PERIOD)
    }

    /// A worker that wakes every `tick` besides its inputs (the supervisor, whose tick also
    /// reaps dead processes and draws progress).
    pub fn ticking(tick: Duration) -> Result<Self, WaitError> {
        Ok(Self {
            waitset: WaitSetBuilder::new()
                .create::<ipc::Service>()
                .map_err(failed)?,
            tick,
        })
    }

    /// Calls `on_wake` once with [`Wake::Started`], then after every wake-up (one of `inputs`
    /// notified, or the heartbeat period passed) with [`Wake::Woken`], until a termination
    /// signal. `on_wake` gets the worker back for bounded waits of its own
    /// ([`Worker::wait_for`]); the inputs stay attached meanwhile.
    pub fn serve<E: From<WaitError>>(
        &self,
        inputs: &[&dyn Wakes],
        mut on_wake: impl FnMut(&Self, Wake) -> Result<(), E>,
    ) -> Result<(), E> {
        self.drive(inputs, |worker| {
            on_wake(worker, Wake::Started)?;
            loop {
                match worker.wait_next()? {
                    Wake::Stop => return Ok(()),
                    wake => on_wake(worker, wake)?,
                }
            }
        })
    }

    /// Runs `body` once with `inputs` and the tick attached: a process that keeps
    /// its own schedule sleeps in [`Worker::wait_for`] and ends when that says [`Wake::Stop`].
    pub fn drive<T, E: From<WaitError>>(
        &self,
        inputs: &[&dyn Wakes],
        body: impl FnOnce(&Self) -> Result<T, E>,
    ) -> Result<T, E> {
        let _guards = inputs
            .iter()
            .map(|input| self.waitset.attach_notification(*input))
            .collect::<Result<Vec<_>, _>>()
            .map_err(failed)?;
        let _tick = self.waitset.attach_interval(self.tick).map_err(failed)?;
        body(self)
    }

    /// One wait of at most `timeout`, inside `serve`'s `on_wake` or `drive`'s body (the inputs
    /// and tick are attached then).
    pub fn wait_for(&self, timeout: Duration) -> Result<Wake, WaitError> {
        self.wait(Some(timeout))
    }

    /// One wait until an input notifies or the tick comes, inside `serve` or `drive`.
    pub fn wait_next(&self) -> Result<Wake, WaitError> {
        self.wait(None)
    }

    fn wait(&self, timeout: Option<Duration>) -> Result<Wake, WaitError> {
        let ignore = |_| CallbackProgression::Continue;
        let result = match timeout {
            Some(t) => self.waitset.wait_and_process_once_with_timeout(ignore, t),
            None => self.waitset.wait_and_process_once(ignore),
        }
        .map_err(failed)?;
        Ok(match result {
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => Wake::Stop,
            _ => Wake::Woken,
        })
    }
}
