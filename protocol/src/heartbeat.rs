//! Every process reports the same way: a `Status` on a period and whenever something
//! noteworthy happens.

use std::cell::Cell;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::clock::monotonic_ns;
use crate::payload::{MessageKind, ProcessKind, ProcessState, Status};
use crate::ports::{PortError, Sender};

/// Counters a process reports in its heartbeat (see [`Status`] for their meaning per process).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Current (or newest seen) episode.
    pub episode: u64,
    /// Newest step handled.
    pub step: u64,
    /// Frames handled.
    pub frames: u64,
    /// Outputs sent (frames, actions or goals).
    pub outputs: u64,
    /// Frames whose action missed its deadline (env-bridge; 0 in the others).
    pub missed_deadlines: u64,
    /// Inputs refused.
    pub refused: u64,
}

/// Sends one process's `Status`.
#[derive(Debug)]
pub struct Heartbeat {
    sender: Sender<Status>,
    kind: ProcessKind,
    // A Cell: the heartbeat sits among ports that a WaitSet borrows for the whole loop.
    last: Cell<Option<Instant>>,
}

impl Heartbeat {
    /// How often a heartbeat is due.
    pub const PERIOD: Duration = Duration::from_millis(250);

    /// A heartbeat for `kind` on `sender`.
    pub fn new(sender: Sender<Status>, kind: ProcessKind) -> Self {
        Self {
            sender,
            kind,
            last: Cell::new(None),
        }
    }

    /// Whether [`Self::PERIOD`] has passed since the last one.
    pub fn due(&self) -> bool {
        self.last.get().is_none_or(|t| t.elapsed() >= Self::PERIOD)
    }

    /// Says "starting" at once: ports are open, the work is not (an interpreter importing, a
    /// model loading). Until a process reports anything else, the supervisor applies its
    /// startup timeout instead of the heartbeat timeout.
    pub fn starting(&self, what: &str) -> Result<(), PortError> {
        self.send(ProcessState::Starting, &Counters::default(), what)
    }

    /// Runs a slow start (`work`) on a scoped thread while this thread says "starting" every
    /// [`Self::PERIOD`], so a long cold start is never mistaken for a hang. The thread's panic,
    /// if any, resumes here.
    pub fn while_starting<T: Send>(
        &self,
        what: &str,
        work: impl FnOnce() -> T + Send,
    ) -> Result<T, PortError> {
        self.while_busy(ProcessState::Starting, &Counters::default(), what, work)
    }

    /// Runs `work` on a scoped thread while this thread reports `state` with `counters` and
    /// the message `what` every [`Self::PERIOD`]: a step that can outlast the heartbeat timeout
    /// (a large world generated under load) is not mistaken for a hang. The thread's panic, if
    /// any, resumes here.
    pub fn while_busy<T: Send>(
        &self,
        state: ProcessState,
        counters: &Counters,
        what: &str,
        work: impl FnOnce() -> T + Send,
    ) -> Result<T, PortError> {
        std::thread::scope(|scope| {
            let (done, finished) = mpsc::sync_channel(1);
            let worker = scope.spawn(move || {
                let value = work();
                // The receiver lives until the scope ends; a failed send cannot happen.
                let _ = done.send(());
                value
            });
            loop {
                self.send(state, counters, what)?;
                if finished.recv_timeout(Self::PERIOD) != Err(mpsc::RecvTimeoutError::Timeout) {
                    break;
                }
            }
            Ok(worker
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
        })
    }

    /// Sends a status now, with `note` (what the process is doing; may be empty).
    pub fn send(
        &self,
        state: ProcessState,
        counters: &Counters,
        note: &str,
    ) -> Result<(), PortError> {
        self.send_message(state, counters, MessageKind::Note, note)
    }

    /// Sends a status now that reports one refused input: which, and why.
    pub fn refusal(
        &self,
        state: ProcessState,
        counters: &Counters,
        why: &str,
    ) -> Result<(), PortError> {
        self.send_message(state, counters, MessageKind::Refusal, why)
    }

    fn send_message(
        &self,
        state: ProcessState,
        counters: &Counters,
        message_kind: MessageKind,
        message: &str,
    ) -> Result<(), PortError> {
        self.last.set(Some(Instant::now()));
        let kind = self.kind;
        self.sender.send_with(|s| {
            s.sent_ns = monotonic_ns();
            s.episode = counters.episode;
            s.step = counters.step;
            s.frames = counters.frames;
            s.outputs = counters.outputs;
            s.missed_deadlines = counters.missed_deadlines;
            s.refused = counters.refused;
            s.process = kind as u32;
            s.state = state as u32;
            s.pid = std::process::id();
            s.reserved = 0;
            s.set_message(message_kind, message);
        })
    }
}
