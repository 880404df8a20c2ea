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

use coi_protocol::exit::EXIT_SETUP;
use coi_protocol::payload::{ProcessKind, ProcessState};
use serde::{Deserialize, Serialize};

use crate::error::RunError;

/// Restart policy of a supervised process (as dora's `restart_policy`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RestartPolicy {
    /// Restarts allowed per process before the run fails.
    pub max_restarts: u32,
    /// Delay before the first restart, ms; doubles each time up to `backoff_max_ms`.
    pub backoff_ms: u64,
    /// Longest delay before a restart, ms.
    pub backoff_max_ms: u64,
    /// A process silent (no status heartbeat) this long is deemed hung, SIGKILLed and
    /// restarted, ms. Processes send one every 250 ms.
    pub heartbeat_timeout_ms: u64,
    /// How long after its spawn a process may take to finish starting (until it reports
    /// anything but "starting": importing an interpreter, loading a model, compiling on a
    /// cold machine) before it is SIGKILLed and restarted, ms; its "starting" heartbeats do
    /// not extend it.
    pub startup_timeout_ms: u64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            max_restarts: 10,
            backoff_ms: 50,
            backoff_max_ms: 2000,
            heartbeat_timeout_ms: 5000,
            startup_timeout_ms: 120_000,
        }
    }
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

/// Where a process runs when it does not run on this host.
#[derive(Debug, Clone)]
pub struct Remote {
    /// The command that runs a program there and execs it (`HostSpec::launch`).
    pub launch: Vec<OsString>,
    /// The deployment of that host's processes.
    pub deployment: String,
    /// Added to the heartbeat timeout: the heartbeats cross a link, which may stay silent this
    /// long (zenoh's lease) before it is even known to be broken.
    pub link_silence: Duration,
}

#[derive(Debug)]
struct Supervised {
    kind: ProcessKind,
    /// `None`: this host.
    remote: Option<Remote>,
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
    /// The CPUs it may run on (empty: the scheduler's choice), at every start.
    cpus: Vec<usize>,
    /// Its nice level at every start (0: the supervisor's own).
    nice: i32,
}

/// The supervised processes of one deployment.
#[derive(Debug)]
pub struct Supervisor {
    deployment: String,
    policy: RestartPolicy,
    procs: Vec<Supervised>,
    /// CPUs by kind, for the processes started after [`Supervisor::pin`].
    pins: Vec<(ProcessKind, Vec<usize>)>,
    /// Nice levels by kind, for the processes started after [`Supervisor::nice`].
    nice: Vec<(ProcessKind, i32)>,
}

impl Supervisor {
    /// A supervisor for `deployment`, logging each process to `<log_dir>/<name>.log`.
    pub fn new(deployment: &str, policy: RestartPolicy) -> Self {
        Self {
            deployment: deployment.to_string(),
            policy,
            procs: Vec::new(),
            pins: Vec::new(),
            nice: Vec::new(),
        }
    }

    /// Runs `kind`, if started after this call, on `cpus` only, at that start and every
    /// restart (empty: on any, the scheduler's choice).
    pub fn pin(&mut self, kind: ProcessKind, cpus: &[usize]) {
        self.pins.retain(|(k, _)| *k != kind);
        self.pins.push((kind, cpus.to_vec()));
    }

    /// Runs `kind`, if started after this call, at nice level `level`, at that start and
    /// every restart.
    pub fn nice(&mut self, kind: ProcessKind, level: i32) {
        self.nice.retain(|(k, _)| *k != kind);
        self.nice.push((kind, level));
    }

    /// Starts `kind` as `program args...`.
    pub fn start(
        &mut self,
        kind: ProcessKind,
        program: PathBuf,
        args: Vec<OsString>,
        log_dir: &Path,
    ) -> Result<(), RunError> {
        self.start_on(kind, None, program, args, log_dir)
    }

    /// Starts `kind` as `program args...` on `remote` (or here), in that host's deployment.
    /// The launch command execs the program, so its pid, its exit and the signals sent to it
    /// are the program's.
    pub fn start_on(
        &mut self,
        kind: ProcessKind,
        remote: Option<Remote>,
        program: PathBuf,
        args: Vec<OsString>,
        log_dir: &Path,
    ) -> Result<(), RunError> {
        let mut p = Supervised {
            kind,
            remote,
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
            cpus: self
                .pins
                .iter()
                .find(|(k, _)| *k == kind)
                .map(|(_, cpus)| cpus.clone())
                .unwrap_or_default(),
            nice: self
                .nice
                .iter()
                .find(|(k, _)| *k == kind)
                .map_or(0, |(_, level)| *level),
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
                let silence = p.remote.as_ref().map_or(Duration::ZERO, |r| r.link_silence);
                let beat = Duration::from_millis(self.policy.heartbeat_timeout_ms);
                (beat + silence, false, p.last_sign)
            } else {
                let start = Duration::from_millis(self.policy.startup_timeout_ms);
                (start, true, p.spawned)
            };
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
    pub fn poll(&mut self) -> Result<Vec<Event>, RunError> {
        let mut events = Vec::new();
        let now = Instant::now();
        for p in &mut self.procs {
            if p.done {
                continue;
            }
            if let Some(child) = p.child.as_mut()
                && let Some(status) = child
                    .try_wait()
                    .map_err(RunError::io("waiting for", &p.program))?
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

fn spawn(deployment: &str, p: &Supervised) -> Result<Child, RunError> {
    let log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&p.log)
        .map_err(RunError::io("opening the log", &p.log))?;
    let err: File = log
        .try_clone()
        .map_err(RunError::io("duplicating the log handle", &p.log))?;
    let mut command = match &p.remote {
        None => {
            let mut command = Command::new(&p.program);
            command.env(coi_protocol::DEPLOYMENT_ENV, deployment);
            command
        }
        Some(remote) => {
            // The environment may not travel (ssh), so `env` sets the deployment over there.
            let (launcher, prefix) = remote.launch.split_first().ok_or_else(|| {
                RunError::Spawn(
                    p.program.clone(),
                    std::io::Error::other("no launch command"),
                )
            })?;
            let mut command = Command::new(launcher);
            let setting = format!("{}={}", coi_protocol::DEPLOYMENT_ENV, remote.deployment);
            command
                .args(prefix)
                .args(["env".into(), OsString::from(setting)])
                .arg(&p.program);
            command
        }
    };
    let cpus = cpu_set(&p.cpus);
    let nice = p.nice;
    // SAFETY: prctl(2), sched_setaffinity(2) and setpriority(2) only, async-signal-safe,
    // between fork and exec, on a set built before the fork. A child must not outlive the thread that
    // supervises it (a killed `coi` would leave it acting).
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if let Some(set) = &cpus
                && libc::sched_setaffinity(0, std::mem::size_of_val(set), set) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // The child is single-threaded here; the threads it starts inherit the level.
            if nice != 0 && libc::setpriority(libc::PRIO_PROCESS, 0, nice) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command
        .args(&p.args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| RunError::Spawn(p.program.clone(), e))
}

/// `cpus` as a CPU set; `None` for an empty list (no pinning).
pub(crate) fn cpu_set(cpus: &[usize]) -> Option<libc::cpu_set_t> {
    if cpus.is_empty() {
        return None;
    }
    // SAFETY: a zeroed cpu_set_t is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &cpu in cpus.iter().filter(|&&c| c < libc::CPU_SETSIZE as usize) {
        // SAFETY: `cpu` is below CPU_SETSIZE.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    Some(set)
}

/// The last lines of a log file.
pub fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(max_restarts: u32) -> RestartPolicy {
        RestartPolicy {
            max_restarts,
            backoff_ms: 10,
            backoff_max_ms: 25,
            heartbeat_timeout_ms: 5_000,
            startup_timeout_ms: 120_000,
        }
    }

    /// A supervisor running `script` under `sh` as `kind`, and its log folder.
    fn supervise(
        kind: ProcessKind,
        script: &str,
        policy: RestartPolicy,
    ) -> (Supervisor, tempfile::TempDir) {
        let logs = tempfile::tempdir().expect("tempdir");
        let mut sup = Supervisor::new("supervisor-test", policy);
        let args = vec!["-c".into(), script.into()];
        sup.start(kind, "/bin/sh".into(), args, logs.path())
            .expect("spawn");
        (sup, logs)
    }

    /// Polls until an event ends the process for good, returning every event on the way.
    fn events_until_done(sup: &mut Supervisor) -> Vec<Event> {
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut events = Vec::new();
        while Instant::now() < deadline {
            for e in sup.poll().expect("poll") {
                let done = matches!(e, Event::GaveUp { .. } | Event::Finished);
                events.push(e);
                if done {
                    return events;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        panic!("the process never ended for good: {events:?}");
    }

    /// The CPUs `pid` may run on, as /proc lists them (e.g. "0-1", "1").
    fn cpus_allowed(pid: u32) -> String {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("status");
        status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .expect("Cpus_allowed_list")
            .trim()
            .to_string()
    }

    #[test]
    fn a_pinned_process_runs_on_its_cpus_after_every_restart() {
        let cpus = crate::task::allowed_cpus();
        let last = *cpus.last().expect("some CPU");
        let logs = tempfile::tempdir().expect("tempdir");
        let mut sup = Supervisor::new("supervisor-test", policy(2));
        sup.pin(ProcessKind::Policy, &[last]);
        let script = |s: &str| vec!["-c".into(), s.into()];
        sup.start(
            ProcessKind::Policy,
            "/bin/sh".into(),
            script("sleep 0.3; exit 3"),
            logs.path(),
        )
        .expect("spawn");
        sup.start(
            ProcessKind::Imaginator,
            "/bin/sh".into(),
            script("sleep 5"),
            logs.path(),
        )
        .expect("spawn");
        let free = cpus_allowed(sup.pid(ProcessKind::Imaginator).expect("running"));
        let first = sup.pid(ProcessKind::Policy).expect("running");
        assert_eq!(cpus_allowed(first), last.to_string());
        let deadline = Instant::now() + Duration::from_secs(20);
        while sup.pid(ProcessKind::Policy).is_none_or(|pid| pid == first) {
            assert!(Instant::now() < deadline, "never restarted");
            sup.poll().expect("poll");
            std::thread::sleep(Duration::from_millis(2));
        }
        let restarted = sup.pid(ProcessKind::Policy).expect("running");
        assert_eq!(
            cpus_allowed(restarted),
            last.to_string(),
            "the restart lost its pin"
        );
        if cpus.len() > 1 {
            assert_ne!(
                free,
                last.to_string(),
                "the unpinned process was pinned too"
            );
        }
        sup.signal(ProcessKind::Imaginator, libc::SIGKILL);
        sup.signal(ProcessKind::Policy, libc::SIGKILL);
    }

    /// The nice level of `pid` ("self" for this process), as /proc/<pid>/stat gives it.
    fn nice_of(pid: &str) -> i32 {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat");
        // Fields after the command's closing parenthesis start at field 3; nice is field 19.
        let (_, rest) = stat.rsplit_once(')').expect("comm");
        rest.split_whitespace()
            .nth(19 - 3)
            .expect("nice field")
            .parse()
            .expect("a number")
    }

    #[test]
    fn a_niced_process_keeps_its_level_after_every_restart() {
        let own = nice_of("self");
        let level = (own + 7).min(19);
        assert_ne!(level, own, "this test runs at the lowest priority already");
        let logs = tempfile::tempdir().expect("tempdir");
        let mut sup = Supervisor::new("supervisor-test", policy(2));
        sup.nice(ProcessKind::Imaginator, level);
        let script = |s: &str| vec!["-c".into(), s.into()];
        sup.start(
            ProcessKind::Imaginator,
            "/bin/sh".into(),
            script("sleep 0.3; exit 3"),
            logs.path(),
        )
        .expect("spawn");
        sup.start(
            ProcessKind::Policy,
            "/bin/sh".into(),
            script("sleep 5"),
            logs.path(),
        )
        .expect("spawn");
        let first = sup.pid(ProcessKind::Imaginator).expect("running");
        assert_eq!(nice_of(&first.to_string()), level);
        let policy_pid = sup.pid(ProcessKind::Policy).expect("running");
        assert_eq!(
            nice_of(&policy_pid.to_string()),
            own,
            "the other process was niced"
        );
        let deadline = Instant::now() + Duration::from_secs(20);
        while sup
            .pid(ProcessKind::Imaginator)
            .is_none_or(|pid| pid == first)
        {
            assert!(Instant::now() < deadline, "never restarted");
            sup.poll().expect("poll");
            std::thread::sleep(Duration::from_millis(2));
        }
        let restarted = sup.pid(ProcessKind::Imaginator).expect("running");
        assert_eq!(
            nice_of(&restarted.to_string()),
            level,
            "the restart lost its level"
        );
        sup.signal(ProcessKind::Imaginator, libc::SIGKILL);
        sup.signal(ProcessKind::Policy, libc::SIGKILL);
    }

    #[test]
    fn restarts_back_off_doubling_to_the_limit_then_give_up() {
        let (mut sup, _logs) = supervise(ProcessKind::Policy, "exit 3", policy(3));
        let events = events_until_done(&mut sup);
        let backoffs: Vec<u128> = events
            .iter()
            .filter_map(|e| match e {
                Event::Exited { backoff, .. } => Some(backoff.as_millis()),
                _ => None,
            })
            .collect();
        assert_eq!(backoffs, [10, 20, 25], "{events:?}");
        let restarted = events
            .iter()
            .filter(|e| matches!(e, Event::Restarted(_)))
            .count();
        assert_eq!(restarted, 3);
        match events.last() {
            Some(Event::GaveUp { reason, .. }) => {
                assert!(reason.contains("exit code 3 after 3 restarts"), "{reason}")
            }
            other => panic!("ended with {other:?}"),
        }
        assert_eq!(sup.restarts(), [(ProcessKind::Policy, 3)]);
    }

    #[test]
    fn a_setup_failure_is_never_retried() {
        let script = format!("echo no venv >&2; exit {EXIT_SETUP}");
        let (mut sup, _logs) = supervise(ProcessKind::Imaginator, &script, policy(5));
        let events = events_until_done(&mut sup);
        assert_eq!(events.len(), 1, "{events:?}");
        match &events[0] {
            Event::GaveUp { reason, .. } => {
                assert!(reason.contains("not retried"), "{reason}");
                assert!(
                    reason.contains("no venv"),
                    "the log's tail is missing: {reason}"
                );
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(sup.restarts(), [(ProcessKind::Imaginator, 0)]);
    }

    #[test]
    fn only_env_bridge_ends_a_run_by_exiting_cleanly() {
        let (mut sup, _logs) = supervise(ProcessKind::EnvBridge, "exit 0", policy(2));
        let events = events_until_done(&mut sup);
        assert!(matches!(events[..], [Event::Finished]), "{events:?}");
        // A policy that exits 0 mid-run has stopped acting: it is restarted like any exit.
        let (mut sup, _logs) = supervise(ProcessKind::Policy, "exit 0", policy(1));
        let events = events_until_done(&mut sup);
        assert!(
            matches!(
                events[..],
                [
                    Event::Exited { .. },
                    Event::Restarted(ProcessKind::Policy),
                    Event::GaveUp { .. }
                ]
            ),
            "{events:?}"
        );
    }

    #[test]
    fn the_startup_timeout_applies_until_ready_then_the_heartbeat_timeout() {
        let slow = RestartPolicy {
            startup_timeout_ms: 500,
            heartbeat_timeout_ms: 60_000,
            ..policy(0)
        };
        let (mut sup, _logs) = supervise(ProcessKind::Policy, "sleep 30", slow);
        let pid = sup.pid(ProcessKind::Policy).expect("running");
        // "starting" heartbeats do not extend the start.
        sup.heartbeat(ProcessKind::Policy, pid, ProcessState::Starting);
        assert!(sup.kill_unresponsive().is_empty(), "killed at once");
        std::thread::sleep(Duration::from_millis(600));
        sup.heartbeat(ProcessKind::Policy, pid, ProcessState::Starting);
        let killed = sup.kill_unresponsive();
        assert_eq!(
            killed,
            [Unresponsive {
                kind: ProcessKind::Policy,
                timeout: Duration::from_millis(500),
                starting: true
            }]
        );
        events_until_done(&mut sup);

        // Once it reported running, only silence longer than the heartbeat timeout kills.
        let ready = RestartPolicy {
            startup_timeout_ms: 100,
            heartbeat_timeout_ms: 2_000,
            ..policy(0)
        };
        let (mut sup, _logs) = supervise(ProcessKind::Policy, "sleep 30", ready);
        let pid = sup.pid(ProcessKind::Policy).expect("running");
        sup.heartbeat(ProcessKind::Policy, pid, ProcessState::Running);
        std::thread::sleep(Duration::from_millis(300));
        assert!(
            sup.kill_unresponsive().is_empty(),
            "the startup timeout still applied"
        );
        std::thread::sleep(Duration::from_millis(2_000));
        let killed = sup.kill_unresponsive();
        assert_eq!(killed.len(), 1);
        assert!(!killed[0].starting);
        sup.shutdown(Duration::from_secs(1));
    }
}
