//! Starting, watching and restarting the worker processes.
//!
//! Liveness comes from two places: the child's exit status (`try_wait`) and iceoryx2's
//! dead-node detection, whose stale resources the supervisor removes on every tick. A process
//! that exits is restarted after a backoff that doubles up to a limit, at most
//! `max_restarts` times; a setup failure (exit code 78) is never retried.

use std::ffi::OsString;
use std::fs::{File, OpenOptions};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use coi_protocol::exit::EXIT_SETUP;
use coi_protocol::payload::{ProcessKind, ProcessState};

use crate::task::RestartPolicy;

/// The process kind named `name` (`env-bridge`, `policy-proc`, `imaginator-proc`).
pub fn kind_by_name(name: &str) -> Option<ProcessKind> {
    ProcessKind::ALL.into_iter().find(|k| k.name() == name)
}

/// Something the supervisor noticed.
#[derive(Debug, Clone)]
pub enum Event {
    /// A process exited (or was killed) and will be restarted after `backoff`.
    Exited {
        /// Which.
        kind: ProcessKind,
        /// How it ended.
        status: String,
        /// Delay before the restart.
        backoff: Duration,
    },
    /// A process was started again.
    Restarted(ProcessKind),
    /// env-bridge finished all episodes and exited with success.
    Finished,
    /// A process failed for good: setup missing or too many restarts.
    GaveUp {
        /// Which.
        kind: ProcessKind,
        /// Why, with the end of its log.
        reason: String,
    },
}

/// A process killed for silence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unresponsive {
    /// Which.
    pub kind: ProcessKind,
    /// How long it was silent.
    pub timeout: Duration,
    /// Whether it was still starting (the startup timeout applied).
    pub starting: bool,
}

impl std::fmt::Display for Unresponsive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = if self.starting {
            "did not finish starting within"
        } else {
            "sent no heartbeat for"
        };
        write!(f, "{} {what} {:?}: killed", self.kind.name(), self.timeout)
    }
}

#[derive(Debug)]
struct Supervised {
    kind: ProcessKind,
    program: PathBuf,
    args: Vec<OsString>,
    child: Option<Child>,
    restarts: u32,
    restart_at: Option<Instant>,
    log: PathBuf,
    done: bool,
    /// Last sign of life: the spawn, or a heartbeat from the current pid.
    last_sign: Instant,
    /// When the current pid was spawned: its start must end within the startup timeout, even
    /// if it keeps saying "starting" (a hung import beside a live heartbeat thread).
    spawned: Instant,
    /// Whether the current pid reported anything but "starting" (its start is over).
    ready: bool,
}

/// The supervised processes of one deployment.
#[derive(Debug)]
pub struct Supervisor {
    deployment: String,
    policy: RestartPolicy,
    procs: Vec<Supervised>,
}

impl Supervisor {
    /// A supervisor for `deployment`, logging each process to `<log_dir>/<name>.log`.
    pub fn new(deployment: &str, policy: RestartPolicy) -> Self {
        Self {
            deployment: deployment.to_string(),
            policy,
            procs: Vec::new(),
        }
    }

    /// Starts `kind` as `program args...`.
    pub fn start(
        &mut self,
        kind: ProcessKind,
        program: PathBuf,
        args: Vec<OsString>,
        log_dir: &Path,
    ) -> anyhow::Result<()> {
        let mut p = Supervised {
            kind,
            program,
            args,
            child: None,
            restarts: 0,
            restart_at: None,
            log: log_dir.join(format!("{}.log", kind.name())),
            done: false,
            last_sign: Instant::now(),
            spawned: Instant::now(),
            ready: false,
        };
        p.child = Some(spawn(&self.deployment, &p)?);
        self.procs.push(p);
        Ok(())
    }

    /// Replaces the arguments `kind` is restarted with (e.g. the episode to resume from).
    pub fn set_args(&mut self, kind: ProcessKind, args: Vec<OsString>) {
        if let Some(p) = self.procs.iter_mut().find(|p| p.kind == kind) {
            p.args = args;
        }
    }

    /// The OS pid of `kind`, if running.
    pub fn pid(&self, kind: ProcessKind) -> Option<u32> {
        self.procs
            .iter()
            .find(|p| p.kind == kind)
            .and_then(|p| p.child.as_ref().map(Child::id))
    }

    /// Sends `signal` to `kind` (fault injection and shutdown).
    pub fn signal(&self, kind: ProcessKind, signal: i32) -> bool {
        match self.pid(kind) {
            // SAFETY: kill(2) with a pid we spawned and still own (not yet reaped).
            Some(pid) => unsafe { libc::kill(pid as i32, signal) == 0 },
            None => false,
        }
    }

    /// Notes a heartbeat in `state` from `pid` (ignored unless it is the current process of
    /// `kind`).
    pub fn heartbeat(&mut self, kind: ProcessKind, pid: u32, state: ProcessState) {
        for p in self.procs.iter_mut().filter(|p| p.kind == kind) {
            if p.child.as_ref().is_some_and(|c| c.id() == pid) {
                p.last_sign = Instant::now();
                p.ready |= state != ProcessState::Starting;
            }
        }
    }

    /// SIGKILLs every running process that is silent for longer than the heartbeat timeout,
    /// or that has not finished starting within the startup timeout of its spawn (its exit is
    /// then handled as any other); returns which, with the timeout that applied.
    pub fn kill_unresponsive(&mut self) -> Vec<Unresponsive> {
        let mut killed = Vec::new();
        for p in &mut self.procs {
            let (timeout, starting, since) = if p.ready {
                (self.policy.heartbeat_timeout_ms, false, p.last_sign)
            } else {
                (self.policy.startup_timeout_ms, true, p.spawned)
            };
            let timeout = Duration::from_millis(timeout);
            if let Some(child) = &p.child
                && since.elapsed() > timeout
            {
                // SAFETY: kill(2) on our own unreaped child.
                unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
                p.last_sign = Instant::now();
                p.spawned = p.last_sign;
                killed.push(Unresponsive {
                    kind: p.kind,
                    timeout,
                    starting,
                });
            }
        }
        killed
    }

    /// Checks every process: reaps exits, schedules and performs restarts.
    pub fn poll(&mut self) -> anyhow::Result<Vec<Event>> {
        let mut events = Vec::new();
        let now = Instant::now();
        for p in &mut self.procs {
            if p.done {
                continue;
            }
            if let Some(child) = p.child.as_mut()
                && let Some(status) = child.try_wait().context("waiting for a child")?
            {
                p.child = None;
                events.push(exited(p, status, &self.policy, now));
            }
            if p.child.is_none()
                && let Some(at) = p.restart_at
                && now >= at
            {
                p.restart_at = None;
                p.restarts += 1;
                p.child = Some(spawn(&self.deployment, p)?);
                p.last_sign = Instant::now();
                p.spawned = p.last_sign;
                p.ready = false;
                events.push(Event::Restarted(p.kind));
            }
        }
        Ok(events)
    }

    /// SIGTERM to everyone, then SIGKILL to whoever is still there after `grace`.
    pub fn shutdown(&mut self, grace: Duration) {
        for p in &mut self.procs {
            p.done = true;
            p.restart_at = None;
            if let Some(child) = &p.child {
                // SAFETY: kill(2) on our own unreaped child.
                unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + grace;
        for p in &mut self.procs {
            if let Some(mut child) = p.child.take() {
                loop {
                    if matches!(child.try_wait(), Ok(Some(_)) | Err(_)) {
                        break;
                    }
                    if Instant::now() >= deadline {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
    }

    /// Restarts so far, per process.
    pub fn restarts(&self) -> Vec<(ProcessKind, u32)> {
        self.procs.iter().map(|p| (p.kind, p.restarts)).collect()
    }
}

fn exited(p: &mut Supervised, status: ExitStatus, policy: &RestartPolicy, now: Instant) -> Event {
    let text = describe(status);
    if status.success() && p.kind == ProcessKind::EnvBridge {
        p.done = true;
        return Event::Finished;
    }
    if status.code() == Some(i32::from(EXIT_SETUP)) {
        p.done = true;
        return Event::GaveUp {
            kind: p.kind,
            reason: format!("{text} (setup problem, not retried):\n{}", log_tail(&p.log)),
        };
    }
    if p.restarts >= policy.max_restarts {
        p.done = true;
        return Event::GaveUp {
            kind: p.kind,
            reason: format!(
                "{text} after {} restarts:\n{}",
                p.restarts,
                log_tail(&p.log)
            ),
        };
    }
    let backoff = Duration::from_millis(
        policy
            .backoff_ms
            .saturating_mul(1u64 << p.restarts.min(20))
            .min(policy.backoff_max_ms),
    );
    p.restart_at = Some(now + backoff);
    Event::Exited {
        kind: p.kind,
        status: text,
        backoff,
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => "ended".into(),
    }
}

fn spawn(deployment: &str, p: &Supervised) -> anyhow::Result<Child> {
    let log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&p.log)
        .with_context(|| format!("opening log {}", p.log.display()))?;
    let err: File = log.try_clone().context("duplicating a log handle")?;
    let mut command = Command::new(&p.program);
    // SAFETY: prctl(2) only, async-signal-safe, between fork and exec. A child must not
    // outlive the thread that supervises it (a killed `coi` would leave it acting).
    unsafe {
        command.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) == 0 {
                Ok(())
            } else {
                Err(std::io::Error::last_os_error())
            }
        });
    }
    command
        .args(&p.args)
        .env(coi_protocol::DEPLOYMENT_ENV, deployment)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", p.program.display()))
}

/// The last lines of a log file.
pub fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}
