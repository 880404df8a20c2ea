//! One `coi run`: open the supervisor's ports, start the processes, publish the instruction
//! schedule, watch everything, write results.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::ffi::OsString;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use coi_protocol::clock::monotonic_ns;
use coi_protocol::config::{
    DEFAULT_GUIDANCE, EnvBridgeConfig, ImaginatorProcConfig, LinkConfig, LinkEnd, PolicyPlugin,
    PolicyProcConfig,
};
use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::payload::{
    Action, Frame, Goal, GoalProducer, Imagination, Instruction, MessageKind, NO_GOAL, OracleFrame,
    ProcessKind, ProcessState, Status, Tick, WorldState,
};
use coi_protocol::{Deployment, Receiver, Role, Sender, Topic, Wake, Wakes, Worker};
use coi_world::Task;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::chain_view::ChainView;
use crate::error::RunError;
use crate::results::{EpisodeResult, GOAL_AGE_BINS, Restart, Segment, Spread, histogram};
use crate::schedule::Schedule;
use crate::stalls::{MissWindow, StallWatch};
use crate::supervisor::{Event, Remote, Supervisor};
use crate::task::{InstructionSpec, PolicyKind, TaskFile};

const TICK: Duration = Duration::from_millis(50);
/// How often a supervisor that frames and actions do not wake reads them: a few frames at the
/// fastest lockstep rates, so the receivers' buffers ([`OBSERVED_BACKLOG`]) hold every frame
/// between two reads with a wide margin.
const OBSERVE_PERIOD: Duration = Duration::from_millis(5);
/// Frames, states and actions the supervisor's receivers hold between two reads (32 frames
/// in 5 ms is 6,400 frames/s; a sample lost all the same shows as frames short of the steps).
const OBSERVED_BACKLOG: usize = 32;
const SHUTDOWN_GRACE: Duration = Duration::from_secs(3);
/// A miss window reaches this far before the status that preceded it: the stall that cost
/// the miss may have begun while that status was on its way.
const MISS_WINDOW_SLACK: Duration = Duration::from_millis(50);

/// Set once any session of this process saw SIGINT/SIGTERM. iceoryx2 turns the signal into
/// a wake-up of one waitset; this carries it to the sessions running beside it (`coi eval`,
/// `coi collect`), so they all shut their processes down instead of finishing their work.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Whether frames and actions must wake the supervisor, each as it comes: where the env waits
/// for its tick of every frame (`sync_schedule`), where a fault is planned at a step (and a
/// restart's first action is timed), and where the schedule switches instructions within an
/// episode; each must land on the frame it is keyed to. Elsewhere the supervisor only counts
/// frames and actions, and reads them every [`OBSERVE_PERIOD`].
fn frames_must_wake(task: &TaskFile) -> bool {
    task.sync_schedule
        || !task.faults.is_empty()
        || task.random_schedule.is_some()
        || task.instructions.len() > 1
}

/// The k for which env-bridge wakes imaginator-proc only on its due frames (every k-th, and
/// each episode's first and last), where those are the only frames it imagines from: it runs
/// on env-bridge's host as imaginator-proc (not the Python worker) and imagines every k frames
/// (not back to back, not adaptively: both look at every frame). A slower imaginator finds
/// the due frames that came while it imagined pending, and goes on at once as before.
fn frame_due_every(task: &TaskFile) -> Option<u64> {
    let spec = &task.imaginator;
    (spec.enabled
        && spec.host.is_none()
        && spec.producer != GoalProducer::Python
        && !spec.continuous
        && spec.adaptive.is_none())
    .then_some(spec.every.max(1))
}

/// Whether `wake` or an earlier wake-up of another session was a termination request.
fn interrupted(wake: Wake) -> bool {
    if wake == Wake::Stop {
        INTERRUPTED.store(true, Ordering::Relaxed);
    }
    INTERRUPTED.load(Ordering::Relaxed)
}

/// How to run a task.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The task.
    pub task: TaskFile,
    /// Parent folder of the run folder.
    pub out_dir: PathBuf,
    /// iceoryx2 deployment name (unique per concurrent run).
    pub deployment: String,
    /// Folder holding the env-bridge, policy-proc and imaginator-proc binaries.
    pub bin_dir: PathBuf,
    /// Show a live progress bar (on a terminal).
    pub progress: bool,
    /// The run folder itself (default: `<out_dir>/<name>-<time>`).
    pub run_dir: Option<PathBuf>,
    /// Counts every frame the run sees (for a caller's own progress display).
    pub frame_counter: Option<Arc<AtomicU64>>,
    /// Print a line per finished episode.
    pub log_episodes: bool,
}

/// What a run produced.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Deployment name.
    pub deployment: String,
    /// Per-episode results.
    pub episodes: Vec<EpisodeResult>,
    /// Restarts per process.
    pub restarts: Vec<(String, u32)>,
    /// Why the run failed, if it did.
    pub failure: Option<String>,
    /// A termination request (Ctrl-C, SIGTERM) ended the run early; its results are partial.
    pub interrupted: bool,
    /// Inputs the processes refused (e.g. invalid instructions), in order, each once.
    pub refusals: Vec<String>,
    /// Dead iceoryx2 nodes (SIGKILLed processes) whose resources the supervisor removed.
    pub dead_nodes_reaped: usize,
    /// Files of the deployment left in shared memory after the run (should be none).
    pub leftover_files: Vec<PathBuf>,
    /// Wall time in seconds.
    pub wall_s: f64,
    /// Frames the supervisor saw per second of wall time.
    pub frames_per_s: f64,
}

struct Ports {
    _node: Node<ipc::Service>,
    instructions: Sender<Instruction>,
    /// Every instruction published, the session's own and others' (`coi instruct`).
    all_instructions: Receiver<Instruction>,
    ticks: Sender<Tick>,
    status: Receiver<Status>,
    frames: Receiver<Frame>,
    states: Receiver<WorldState>,
    goals: Receiver<Goal>,
    imaginations: Receiver<Imagination>,
    actions: Receiver<Action>,
}

impl Ports {
    fn open(deployment: &Deployment) -> Result<Self, RunError> {
        let node = deployment.node(Role::Supervisor)?;
        Ok(Self {
            instructions: deployment.sender(&node)?,
            all_instructions: deployment.receiver(&node, 4)?,
            ticks: deployment.sender(&node)?,
            status: deployment.receiver(&node, 16)?,
            frames: deployment.receiver(&node, OBSERVED_BACKLOG)?,
            states: deployment.receiver(&node, OBSERVED_BACKLOG)?,
            goals: deployment.receiver(&node, 2)?,
            imaginations: deployment.receiver(&node, 2)?,
            actions: deployment.receiver(&node, OBSERVED_BACKLOG)?,
            _node: node,
        })
    }
}

struct SegmentState {
    index: usize,
    spec: InstructionSpec,
    start: Box<WorldState>,
    started: bool,
    success_step: Option<u64>,
    /// The most units seen so far (explore's distance can shrink again; counts cannot).
    units: f64,
    /// The id of an instruction published from outside the schedule (`coi instruct`) that
    /// this segment follows; `None` for the schedule's own.
    outside_id: Option<u32>,
}

struct EpisodeState {
    result: EpisodeResult,
    misses_at_start: u64,
    /// When the session saw its first frame (the machine's stalls are counted from here).
    started_at: Instant,
    strip: ChainView,
    segment: SegmentState,
    last_state: Option<Box<WorldState>>,
    last_goal_seq: Option<u64>,
    first_rendered_ns: u64,
    /// When each frame seen was rendered, by step (a goal's latency is measured from it).
    rendered_ns: HashMap<u64, u64>,
    goal_ages: Vec<f64>,
    goal_latencies_ms: Vec<f64>,
}

struct Session<'a> {
    task: &'a TaskFile,
    schedule: Schedule,
    ports: &'a Ports,
    run_dir: PathBuf,
    next_instruction_id: u32,
    episode: Option<EpisodeState>,
    /// The episode a restarted env-bridge starts with: the one in progress, or once an
    /// episode's end frame was seen, the next (env-bridge finishes a recording before it sends
    /// the end frame, so nothing of a finished episode is run twice).
    resume_from: u64,
    done: Vec<EpisodeResult>,
    env_misses: u64,
    /// When env-bridge's last status arrived.
    last_env_status: Option<Instant>,
    /// Real-time runs: the watch on the machine's stalls.
    stalls: Option<StallWatch>,
    /// Real-time runs: the status windows in which env-bridge reported new misses.
    miss_windows: Vec<MissWindow>,
    frames_seen: u64,
    faults_fired: Vec<bool>,
    /// The pid each fault injection last killed, per process.
    killed_pids: HashMap<ProcessKind, u32>,
    /// (kind, restart time ns, index of the Restart record in the current episode)
    awaiting_output: Vec<(ProcessKind, Option<u64>, usize)>,
    refusals: Vec<String>,
    bar: Option<ProgressBar>,
    dead_nodes_reaped: usize,
    frame_counter: Option<Arc<AtomicU64>>,
    log_episodes: bool,
    /// Episode whose first instruction was already published ahead of its first frame.
    first_published_for: Option<u64>,
    /// Instructions others published into the deployment, by id.
    outside_instructions: BTreeMap<u32, String>,
    /// The newest goal seen (sequence numbers only grow).
    last_goal_seq: Option<u64>,
    /// Actions received whose frames are not handled yet: an action is counted after the
    /// frame it answers, in that frame's episode, however the two were batched.
    pending_actions: VecDeque<Action>,
}

/// Runs a task to the end (all episodes) and returns the report.
pub fn run(opts: &RunOptions) -> Result<RunReport, RunError> {
    let started = Instant::now();
    let task = &opts.task;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let run_dir = opts
        .run_dir
        .clone()
        .unwrap_or_else(|| opts.out_dir.join(format!("{}-{stamp}", task.name)));
    for sub in ["logs", "results", "episodes"] {
        let dir = run_dir.join(sub);
        std::fs::create_dir_all(&dir).map_err(RunError::io("creating", &dir))?;
    }
    let task_json = run_dir.join("task.json");
    std::fs::write(&task_json, serde_json::to_vec_pretty(task)?)
        .map_err(RunError::io("writing", &task_json))?;
    let deployment = Deployment::new(&opts.deployment)?;
    // Dropped last: if this run dies on an error path, the next `coi` finds its leftovers.
    let _registration = deployment.register()?;
    // The remote host's deployment, checked (its name is longer) before anything starts, and
    // registered here too: with both hosts on one machine (network namespaces) a killed run's
    // remote files are then swept like its own.
    let remote = placement(task, ProcessKind::Imaginator, &opts.deployment)
        .map(|r| Deployment::new(&r.deployment))
        .transpose()?;
    let _remote_registration = remote.as_ref().map(Deployment::register).transpose()?;
    let ports = Ports::open(&deployment)?;
    let mut session = Session {
        task,
        schedule: Schedule::new(task),
        ports: &ports,
        run_dir: run_dir.clone(),
        next_instruction_id: 1,
        episode: None,
        resume_from: task.first_episode,
        done: Vec::new(),
        env_misses: 0,
        last_env_status: None,
        stalls: matches!(task.pacing, coi_world::Pacing::RealTime { .. })
            .then(|| StallWatch::start(&crate::task::allowed_cpus())),
        miss_windows: Vec::new(),
        frames_seen: 0,
        faults_fired: vec![false; task.faults.len()],
        killed_pids: HashMap::new(),
        awaiting_output: Vec::new(),
        refusals: Vec::new(),
        bar: (opts.progress && std::io::stderr().is_terminal()).then(ProgressBar::hidden),
        dead_nodes_reaped: 0,
        first_published_for: None,
        outside_instructions: BTreeMap::new(),
        last_goal_seq: None,
        pending_actions: VecDeque::new(),
        frame_counter: opts.frame_counter.clone(),
        log_episodes: opts.log_episodes,
    };
    let first = session.schedule.first(task.first_episode)?.1;
    session.publish_instruction(&first.text)?;
    let mut supervisor = Supervisor::new(&opts.deployment, task.restart);
    for (kind, _, cpus) in task.cpus.pins() {
        supervisor.pin(kind, cpus);
    }
    for (kind, _, level) in task.nice.levels() {
        supervisor.nice(kind, level);
    }
    let failure = match session.supervise(&mut supervisor, opts, &deployment) {
        Ok(failure) => failure,
        Err(e) => Some(format!("{e:#}")),
    };
    supervisor.shutdown(SHUTDOWN_GRACE);
    let failure = match (
        failure,
        release_remote(task, &opts.bin_dir, &opts.deployment),
    ) {
        (failure, Ok(())) => failure,
        (None, Err(e)) => Some(format!("{e:#}")),
        (Some(failure), Err(e)) => Some(format!("{failure}; then {e:#}")),
    };
    if let Some(bar) = &session.bar {
        bar.finish_and_clear();
    }
    session.finish_episode()?;
    let restarts = supervisor
        .restarts()
        .into_iter()
        .map(|(k, n)| (k.name().to_string(), n))
        .collect();
    let frames_seen = session.frames_seen;
    let dead_nodes_reaped = session.dead_nodes_reaped;
    let refusals = std::mem::take(&mut session.refusals);
    let episodes = std::mem::take(&mut session.done);
    drop(session);
    drop(ports);
    let _ = deployment.release();
    let wall_s = started.elapsed().as_secs_f64();
    let report = RunReport {
        run_dir: run_dir.clone(),
        deployment: opts.deployment.clone(),
        episodes,
        restarts,
        failure,
        interrupted: INTERRUPTED.load(Ordering::Relaxed),
        leftover_files: deployment.leftover_files(),
        refusals,
        dead_nodes_reaped,
        wall_s,
        frames_per_s: frames_seen as f64 / wall_s.max(1e-9),
    };
    let summary = run_dir.join("summary.json");
    std::fs::write(&summary, serde_json::to_vec_pretty(&report)?)
        .map_err(RunError::io("writing", &summary))?;
    Ok(report)
}

/// Counts a published goal: a real one only if it has an embedding (the `delay` stand-in's
/// goals have none, and no other producer may publish an empty one).
fn count_goal(result: &mut EpisodeResult, goal: &Goal) {
    if goal.dim > 0 {
        result.goals += 1;
        result.goal_dims.insert(goal.dim);
        result
            .goal_producers
            .insert(GoalProducer::from_u32(goal.producer).map_or_else(
                || format!("unknown ({})", goal.producer),
                |p| p.name().to_string(),
            ));
        let norm = goal
            .embedding()
            .iter()
            .map(|v| f64::from(*v).powi(2))
            .sum::<f64>()
            .sqrt();
        result.smallest_goal_norm = Some(result.smallest_goal_norm.map_or(norm, |n| n.min(norm)));
    } else {
        result.empty_goals += 1;
    }
}

/// `path` from the working directory (processes may be started elsewhere).
fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// The one argument a process gets: its typed config (`coi_protocol::config`) as JSON.
fn proc_args(
    task: &TaskFile,
    kind: ProcessKind,
    first_episode: u64,
    run_dir: &Path,
    deployment: &str,
) -> Result<Vec<OsString>, RunError> {
    let config =
        match kind {
            ProcessKind::EnvBridge => serde_json::to_string(&EnvBridgeConfig {
                seed: task.seed,
                episodes: task.episodes,
                first_episode: first_episode.max(task.first_episode),
                rules: task.rules.clone(),
                pacing: task.pacing,
                record_dir: task.record.then(|| absolute(&run_dir.join("episodes"))),
                await_supervisor: task.sync_schedule,
                oracle: task.oracle,
                labels: task.labels,
                guard_lava: task.guard_lava,
                render: task.render,
                frame_due_every: frame_due_every(task).unwrap_or(0),
                ..EnvBridgeConfig::default()
            })?,
            ProcessKind::Policy => {
                let spec = &task.policy;
                let policy =
                    match spec.kind {
                        PolicyKind::Expert => PolicyPlugin::Expert {
                            survival: spec.expert.survival,
                        },
                        PolicyKind::Random => PolicyPlugin::Random {},
                        PolicyKind::PolicyNet => PolicyPlugin::PolicyNet {
                            weights: absolute(&spec.weights.clone().unwrap_or_else(|| {
                                task.weights_dir.join("policy_net.safetensors")
                            })),
                            guidance: spec.guidance.unwrap_or(DEFAULT_GUIDANCE),
                            greedy: spec.greedy,
                        },
                    };
                let defaults = PolicyProcConfig::default();
                serde_json::to_string(&PolicyProcConfig {
                    policy,
                    seed: task.seed,
                    perturb: spec.perturb,
                    sync_every: spec.sync_every,
                    threads: spec.threads.unwrap_or(defaults.threads),
                    ..defaults
                })?
            }
            ProcessKind::Imaginator => {
                let spec = &task.imaginator;
                let defaults = ImaginatorProcConfig::default();
                serde_json::to_string(&ImaginatorProcConfig {
                    producer: spec.producer,
                    delay_ms: spec.delay_ms,
                    every: spec.every,
                    continuous: spec.continuous,
                    adaptive: spec.adaptive,
                    weights_dir: absolute(&task.weights_dir),
                    seed: task.seed,
                    threads: spec.threads.unwrap_or(defaults.threads),
                    goal_generator: spec.goal_generator,
                    plugin: spec.plugin.clone(),
                    slowdown: spec.slowdown,
                    wake_on_due_frames: frame_due_every(task).is_some(),
                    ..defaults
                })?
            }
            ProcessKind::Link | ProcessKind::RemoteLink => {
                serde_json::to_string(&link_config(task, kind, deployment))?
            }
        };
    Ok(vec!["--config".into(), config.into()])
}

/// The services a link carries: frames and instructions to the imaginator's host (and the
/// oracle's look-ahead frames when it is the producer), its goals, imaginations and statuses
/// back.
fn link_config(task: &TaskFile, kind: ProcessKind, deployment: &str) -> LinkConfig {
    let mut out = vec![Frame::SERVICE, Instruction::SERVICE];
    if task.imaginator.producer == GoalProducer::Oracle {
        out.push(OracleFrame::SERVICE);
    }
    let back = vec![Goal::SERVICE, Imagination::SERVICE, Status::SERVICE];
    let (end, send, receive) = match kind {
        ProcessKind::RemoteLink => (LinkEnd::Remote, back, out),
        _ => (LinkEnd::Local, out, back),
    };
    let host = task
        .imaginator
        .host
        .as_ref()
        .and_then(|h| task.hosts.get(h));
    LinkConfig {
        end,
        key: deployment.to_string(),
        endpoint: host.map(|h| h.endpoint.clone()).unwrap_or_default(),
        send: send.into_iter().map(String::from).collect(),
        receive: receive.into_iter().map(String::from).collect(),
        lease_ms: host.map_or(LinkConfig::default().lease_ms, |h| h.lease_ms),
    }
}

/// Where `kind` runs: on the imaginator's host (the imaginator and the remote end of its link,
/// in the deployment `<deployment>-<host>`), or here.
fn placement(task: &TaskFile, kind: ProcessKind, deployment: &str) -> Option<Remote> {
    let name = task
        .imaginator
        .host
        .as_ref()
        .filter(|_| task.imaginator.enabled)?;
    let host = task.hosts.get(name)?;
    matches!(kind, ProcessKind::Imaginator | ProcessKind::RemoteLink).then(|| Remote {
        launch: host.launch.iter().map(OsString::from).collect(),
        deployment: remote_deployment(deployment, name),
        link_silence: Duration::from_millis(host.lease_ms),
    })
}

/// The deployment of a remote host's processes: its own, so that two "hosts" on one machine
/// (network namespaces, tests) never meet in shared memory, only through the link.
pub fn remote_deployment(deployment: &str, host: &str) -> String {
    format!("{deployment}-{host}")
}

/// The program that plays `kind`, with its arguments: the process's binary in `bin_dir`, or for a
/// Python goal producer the venv's interpreter running `coi_plugins.worker` in its place.
fn program(
    task: &TaskFile,
    kind: ProcessKind,
    bin_dir: &Path,
    args: Vec<OsString>,
) -> Result<(PathBuf, Vec<OsString>), RunError> {
    let module = match kind {
        ProcessKind::Imaginator if task.imaginator.producer == GoalProducer::Python => {
            "coi_plugins.worker"
        }
        ProcessKind::Link | ProcessKind::RemoteLink => "coi_plugins.link",
        _ => return Ok((bin_dir.join(kind.name()), args)),
    };
    let venv = coi_protocol::PythonEnv::locate().map_err(RunError::NoPython)?;
    let module = ["-m", module].map(OsString::from);
    Ok((
        venv.root.join("bin/python"),
        module.into_iter().chain(args).collect(),
    ))
}

/// Removes what the remote host's deployment left in its shared memory (a SIGKILLed process's
/// files), by `coi release` run there once its processes are gone.
fn release_remote(task: &TaskFile, bin_dir: &Path, deployment: &str) -> Result<(), RunError> {
    let Some(remote) = placement(task, ProcessKind::Imaginator, deployment) else {
        return Ok(());
    };
    let coi = bin_dir.join("coi");
    let (launcher, prefix) = remote.launch.split_first().ok_or(RunError::Spawn(
        coi.clone(),
        std::io::Error::other("no launch command"),
    ))?;
    let mut child = std::process::Command::new(launcher)
        .args(prefix)
        .arg(&coi)
        .args(["release".into(), OsString::from(&remote.deployment)])
        .stdin(std::process::Stdio::null())
        .spawn()
        .map_err(|e| RunError::Spawn(coi.clone(), e))?;
    // A host that cannot be reached must not keep `coi` from ending.
    let deadline = Instant::now() + RELEASE_TIMEOUT;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return Ok(()),
            Ok(Some(status)) => break status.to_string(),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(TICK),
            Ok(None) => {
                let _ = child.kill();
                let _ = child.wait();
                break format!("no answer within {RELEASE_TIMEOUT:?}");
            }
            Err(e) => return Err(RunError::io("waiting for", &coi)(e)),
        }
    };
    Err(RunError::Remote(remote.deployment, status))
}

/// How long `coi release` may take on the remote host.
const RELEASE_TIMEOUT: Duration = Duration::from_secs(10);

impl Session<'_> {
    fn supervise(
        &mut self,
        supervisor: &mut Supervisor,
        opts: &RunOptions,
        deployment: &Deployment,
    ) -> Result<Option<String>, RunError> {
        let logs = self.run_dir.join("logs");
        let mut kinds = vec![ProcessKind::Policy];
        if self.task.imaginator.enabled {
            kinds.push(ProcessKind::Imaginator);
            if self.task.imaginator.host.is_some() {
                // The remote end listens, the local end connects to it.
                kinds.extend([ProcessKind::RemoteLink, ProcessKind::Link]);
            }
        }
        for &kind in &kinds {
            let args = proc_args(self.task, kind, 0, &self.run_dir, &opts.deployment)?;
            let (program, args) = program(self.task, kind, &opts.bin_dir, args)?;
            let remote = placement(self.task, kind, &opts.deployment);
            supervisor.start_on(kind, remote, program, args, &logs)?;
        }
        let ports = self.ports;
        // States are not attached: a state always comes just before its frame, and every wake
        // handles states first. Frames and actions wake the supervisor only where something
        // must land on its frame; otherwise it reads them every OBSERVE_PERIOD. A wake-up per
        // frame and per action costs the acting pair the wake of another CPU each time (`coi
        // bench`, pinned, no goal: "IPC and waiting" 0.19 ms of a 1.4 ms frame before, 0.09 after).
        let frames_wake = frames_must_wake(self.task);
        let mut inputs: Vec<&dyn Wakes> = vec![&ports.status, &ports.goals, &ports.imaginations];
        if frames_wake {
            inputs.extend([&ports.frames as &dyn Wakes, &ports.actions]);
        }
        let tick = if frames_wake { TICK } else { OBSERVE_PERIOD };
        Worker::ticking(tick)?.drive(&inputs, |worker| {
            self.supervise_started(worker, supervisor, opts, deployment, kinds.len(), &logs)
        })
    }

    /// [`Self::supervise`] once the policy and the imaginator are started: waits for them to
    /// run, starts the env, then supervises until the end.
    fn supervise_started(
        &mut self,
        worker: &Worker,
        supervisor: &mut Supervisor,
        opts: &RunOptions,
        deployment: &Deployment,
        workers: usize,
        logs: &Path,
    ) -> Result<Option<String>, RunError> {
        // The env starts once the workers said they run, so its first frames find a policy.
        let ready_by = Instant::now() + Duration::from_millis(self.task.restart.startup_timeout_ms);
        let mut ready = BTreeSet::new();
        while ready.len() < workers && Instant::now() < ready_by {
            if interrupted(worker.wait_for(TICK)?) {
                return Ok(Some("interrupted".into()));
            }
            self.ports.status.drain_events()?;
            while let Some(s) = self.ports.status.receive()? {
                if let (Some(kind), Some(state)) = (
                    ProcessKind::from_u32(s.process),
                    ProcessState::from_u32(s.state),
                ) {
                    supervisor.heartbeat(kind, s.pid, state);
                }
                if s.state == ProcessState::Running as u32 {
                    ready.insert(s.process);
                }
            }
            for event in supervisor.poll()? {
                if let Event::GaveUp { kind, reason } = event {
                    return Ok(Some(format!("{} failed: {reason}", kind.name())));
                }
            }
            self.ports.instructions.update_connections()?;
        }
        let args = proc_args(
            self.task,
            ProcessKind::EnvBridge,
            0,
            &self.run_dir,
            &opts.deployment,
        )?;
        supervisor.start(
            ProcessKind::EnvBridge,
            opts.bin_dir.join("env-bridge"),
            args,
            logs,
        )?;
        let mut last_reap = Instant::now();
        loop {
            if interrupted(worker.wait_next()?) {
                return Ok(Some("interrupted".into()));
            }
            self.drain(supervisor)?;
            let mut finished = false;
            for event in supervisor.poll()? {
                match event {
                    Event::Exited {
                        kind,
                        status,
                        backoff,
                    } => {
                        if kind == ProcessKind::EnvBridge {
                            supervisor.set_args(
                                kind,
                                proc_args(
                                    self.task,
                                    kind,
                                    self.resume_from,
                                    &self.run_dir,
                                    &opts.deployment,
                                )?,
                            );
                        }
                        self.note_exit(kind, &status);
                        self.println(&format!(
                            "{} {status}; restarting in {} ms",
                            kind.name(),
                            backoff.as_millis()
                        ));
                    }
                    Event::Restarted(kind) => {
                        let now = monotonic_ns();
                        for entry in self.awaiting_output.iter_mut().filter(|e| e.0 == kind) {
                            entry.1.get_or_insert(now);
                        }
                    }
                    Event::Finished => finished = true,
                    Event::GaveUp { kind, reason } => {
                        return Ok(Some(format!("{} failed: {reason}", kind.name())));
                    }
                }
            }
            if finished {
                self.drain(supervisor)?;
                return Ok(None);
            }
            if last_reap.elapsed() >= Duration::from_millis(200) {
                // SIGKILLed peers leave stale shared memory (and keep counting as subscribers).
                self.dead_nodes_reaped += deployment.reap_dead_nodes()?.1;
                last_reap = Instant::now();
                for killed in supervisor.kill_unresponsive() {
                    self.println(&killed.to_string());
                }
            }
            self.ports.instructions.update_connections()?;
            self.update_bar(supervisor);
        }
    }

    fn drain(&mut self, supervisor: &mut Supervisor) -> Result<(), RunError> {
        let p = &self.ports;
        p.status.drain_events()?;
        p.states.drain_events()?;
        p.frames.drain_events()?;
        p.goals.drain_events()?;
        p.imaginations.drain_events()?;
        p.actions.drain_events()?;
        while let Some(s) = self.ports.status.receive()? {
            if let (Some(kind), Some(state)) = (
                ProcessKind::from_u32(s.process),
                ProcessState::from_u32(s.state),
            ) {
                supervisor.heartbeat(kind, s.pid, state);
            }
            if s.process == ProcessKind::EnvBridge as u32 {
                let now = Instant::now();
                if s.missed_deadlines > self.env_misses {
                    let from = self.last_env_status.unwrap_or(now);
                    self.miss_windows.push(MissWindow {
                        from: from.checked_sub(MISS_WINDOW_SLACK).unwrap_or(from),
                        to: now,
                        misses: s.missed_deadlines - self.env_misses,
                    });
                }
                self.env_misses = s.missed_deadlines;
                self.last_env_status = Some(now);
            }
            if MessageKind::from_u32(s.message_kind) == Some(MessageKind::Refusal) {
                let who = ProcessKind::from_u32(s.process).map_or("?", |k| k.name());
                let line = format!("{who}: refused {}", s.message());
                if !self.refusals.contains(&line) {
                    self.refusals.push(line.clone());
                    self.println(&line);
                    if let Some(ep) = self.episode.as_mut() {
                        ep.result.refusals.push(line);
                    }
                }
            }
        }
        while let Some(state) = self.ports.states.receive()? {
            self.on_state(&state)?;
        }
        while let Some(instruction) = self.ports.all_instructions.receive()? {
            let own = (1..self.next_instruction_id).contains(&instruction.id);
            if let (false, Ok(text)) = (own, instruction.text()) {
                self.outside_instructions
                    .insert(instruction.id, text.to_string());
            }
        }
        // Before the frames: every action taken now answers a frame already sent.
        while let Some(action) = self.ports.actions.receive()? {
            self.pending_actions.push_back(*action);
        }
        while let Some(frame) = self.ports.frames.receive()? {
            // The env sends a step's state before its frame: handle any state that arrived
            // meanwhile first, so the frame's tick follows its state's instruction switch.
            while let Some(state) = self.ports.states.receive()? {
                self.on_state(&state)?;
            }
            self.count_actions_before(&frame);
            self.on_frame(&frame)?;
            // After the frame: a kill at an episode's last step comes once its end was seen.
            self.inject_faults(&frame, supervisor);
        }
        while let Some(im) = self.ports.imaginations.receive()? {
            if let Some(ep) = self
                .episode
                .as_mut()
                .filter(|e| e.result.episode == im.source_episode)
            {
                ep.strip.on_imagination(im.source_step, &im.pixels);
            }
        }
        while let Some(goal) = self.ports.goals.receive()? {
            // A link that reconnects, or restarts, brings the goal in force again: count it once.
            if self.last_goal_seq.is_some_and(|seen| goal.seq <= seen) {
                continue;
            }
            self.last_goal_seq = Some(goal.seq);
            let arrived_ns = monotonic_ns();
            if let Some(ep) = self.episode.as_mut() {
                count_goal(&mut ep.result, &goal);
                let source = ep.rendered_ns.get(&goal.source_step);
                if let Some(&rendered) = source.filter(|_| goal.source_episode == ep.result.episode)
                {
                    let ms = arrived_ns.saturating_sub(rendered) as f64 / 1e6;
                    ep.goal_latencies_ms.push(ms);
                }
            }
            // A remote imaginator stamps its goals with its own host's clock.
            let remote = self.task.imaginator.host.is_some();
            let published = if remote {
                arrived_ns
            } else {
                goal.published_ns
            };
            self.first_output(ProcessKind::Imaginator, published);
        }
        while let Some(action) = self.pending_actions.pop_front() {
            self.count_action(&action);
        }
        Ok(())
    }

    /// Counts the pending actions that answer frames before `frame` (an episode's actions
    /// before its end frame closes it).
    fn count_actions_before(&mut self, frame: &Frame) {
        while let Some(action) = self
            .pending_actions
            .pop_front_if(|a| (a.episode, a.step) < (frame.episode, frame.step))
        {
            self.count_action(&action);
        }
    }

    /// Counts `action` into its episode (one already closed counts it no more).
    fn count_action(&mut self, action: &Action) {
        if let Some(ep) = self
            .episode
            .as_mut()
            .filter(|e| e.result.episode == action.episode)
        {
            ep.result.actions += 1;
            // A running mean, so that the figure needs no list of every action.
            let n = ep.result.actions as f64;
            ep.result.decide_ms += (action.decide_ns as f64 / 1e6 - ep.result.decide_ms) / n;
            if action.goal_seq == NO_GOAL && ep.last_goal_seq.is_none() {
                ep.result.actions_before_first_goal += 1;
            } else if action.goal_seq == NO_GOAL {
                ep.result.actions_that_lost_their_goal += 1;
            } else if ep.last_goal_seq != Some(action.goal_seq) {
                ep.result.goals_acted_on += 1;
                ep.last_goal_seq = Some(action.goal_seq);
            }
            if action.goal_seq != NO_GOAL && action.goal_step <= action.step {
                ep.goal_ages.push((action.step - action.goal_step) as f64);
            }
        }
        self.first_output(ProcessKind::Policy, monotonic_ns());
    }

    fn first_output(&mut self, kind: ProcessKind, at_ns: u64) {
        let Some(ep) = self.episode.as_mut() else {
            return;
        };
        self.awaiting_output.retain(|&(k, restarted_ns, index)| {
            let Some(restarted_ns) = restarted_ns.filter(|_| k == kind) else {
                return true;
            };
            if at_ns <= restarted_ns {
                return true;
            }
            if let Some(r) = ep.result.restarts.get_mut(index) {
                r.first_output_ms = Some((at_ns - restarted_ns) as f64 / 1e6);
            }
            false
        });
    }

    fn note_exit(&mut self, kind: ProcessKind, status: &str) {
        if let Some(ep) = self.episode.as_mut() {
            ep.result.restarts.push(Restart {
                process: kind.name().to_string(),
                at_step: ep.result.steps,
                status: status.to_string(),
                first_output_ms: None,
            });
            let index = ep.result.restarts.len() - 1;
            // A restarted process that dies before its first output never published: its
            // restart keeps no first output, rather than the next instance's.
            self.awaiting_output.retain(|entry| entry.0 != kind);
            // Only these two have an output whose first arrival the session sees.
            if matches!(kind, ProcessKind::Policy | ProcessKind::Imaginator) {
                self.awaiting_output.push((kind, None, index));
            }
        }
    }

    fn on_state(&mut self, state: &WorldState) -> Result<(), RunError> {
        // A new episode, or the same one again from its start (env-bridge was restarted).
        if self
            .episode
            .as_ref()
            .is_none_or(|e| e.result.episode != state.episode || state.step < e.result.steps)
        {
            self.finish_episode()?;
            self.start_episode(state)?;
        }
        let Some(ep) = self.episode.as_mut() else {
            return Ok(());
        };
        ep.result.steps = state.step;
        ep.last_state = Some(Box::new(*state));
        let seg = &mut ep.segment;
        if !seg.started {
            *seg.start = *state;
            seg.started = true;
        }
        let spec = &seg.spec;
        let task = Task::from_instruction(&spec.text);
        if seg.success_step.is_none() && task.is_some_and(|t| t.succeeded(&seg.start, state)) {
            seg.success_step = Some(state.step - seg.start.step);
        }
        if let Some(t) = task {
            seg.units = t.more_units(seg.units, &seg.start, state);
        }
        let elapsed = state.step - seg.start.step;
        let switch = spec.frames.is_some_and(|n| elapsed >= n)
            || spec.achievement.as_deref().is_some_and(|a| {
                state.achievement(a) - seg.start.achievement(a).min(state.achievement(a))
                    >= spec.count.unwrap_or(1)
            })
            || (spec.until_success && seg.success_step.is_some());
        if switch && let Some((index, spec)) = self.schedule.next(seg.index, &seg.spec)? {
            self.close_segment();
            self.publish_instruction(&spec.text)?;
            if let Some(ep) = self.episode.as_mut() {
                ep.segment = SegmentState {
                    index,
                    spec,
                    start: Box::new(*state),
                    started: true,
                    success_step: None,
                    units: 0.0,
                    outside_id: None,
                };
            }
        }
        Ok(())
    }

    fn inject_faults(&mut self, frame: &Frame, supervisor: &Supervisor) {
        for (fault, fired) in self.task.faults.iter().zip(self.faults_fired.iter_mut()) {
            if *fired || fault.episode != frame.episode || frame.step < fault.step {
                continue;
            }
            let Some(kind) = ProcessKind::from_name(&fault.process) else {
                continue;
            };
            // One kill per process instance: a fault due while its process is still down, or
            // already killed and not yet reaped, waits for the next one (two kills of one pid
            // would make one restart).
            let Some(pid) = supervisor.pid(kind) else {
                continue;
            };
            if self.killed_pids.get(&kind) == Some(&pid) {
                continue;
            }
            if fault.after_recovery && self.awaiting_output.iter().any(|entry| entry.0 == kind) {
                continue;
            }
            *fired = supervisor.signal(kind, libc::SIGKILL);
            if *fired {
                self.killed_pids.insert(kind, pid);
            }
        }
    }

    fn on_frame(&mut self, frame: &Frame) -> Result<(), RunError> {
        self.frames_seen += 1;
        if let Some(counter) = &self.frame_counter {
            counter.fetch_add(1, Ordering::Relaxed);
        }
        self.record_frame(frame)?;
        if self.task.sync_schedule {
            self.ports.ticks.send_with(|t| {
                t.episode = frame.episode;
                t.step = frame.step;
            })?;
        }
        Ok(())
    }

    fn record_frame(&mut self, frame: &Frame) -> Result<(), RunError> {
        self.follow_outside_instruction(frame);
        let Some(ep) = self
            .episode
            .as_mut()
            .filter(|e| e.result.episode == frame.episode)
        else {
            return Ok(());
        };
        ep.result.frames_seen += 1;
        if frame.is_start() {
            ep.first_rendered_ns = frame.rendered_ns;
        } else if ep.first_rendered_ns > 0 {
            ep.result.env_seconds = (frame.rendered_ns - ep.first_rendered_ns) as f64 / 1e9;
            ep.result.env_fps = frame.step as f64 / ep.result.env_seconds.max(1e-9);
        }
        ep.rendered_ns.insert(frame.step, frame.rendered_ns);
        ep.strip.on_frame(frame.step, &frame.pixels);
        if frame.is_end() {
            ep.result.died = frame.flags & Frame::PLAYER_DIED != 0;
            self.finish_episode()?;
            let next = frame.episode + 1;
            self.resume_from = next;
            if next < self.task.episodes {
                // The next episode's first instruction goes out before its first frame.
                let (_, spec) = self.schedule.first(next)?;
                self.publish_instruction(&spec.text)?;
                self.first_published_for = Some(next);
            }
        }
        Ok(())
    }

    fn start_episode(&mut self, state: &WorldState) -> Result<(), RunError> {
        let (index, spec) = self.schedule.first(state.episode)?;
        self.resume_from = state.episode;
        self.episode = Some(EpisodeState {
            result: EpisodeResult {
                episode: state.episode,
                seed: self.task.seed + state.episode,
                frames_seen: 0,
                steps: state.step,
                missed_actions: 0,
                machine_stalls: None,
                missed_actions_in_stalls: None,
                actions: 0,
                actions_before_first_goal: 0,
                actions_that_lost_their_goal: 0,
                goals_acted_on: 0,
                goals: 0,
                empty_goals: 0,
                goal_dims: Default::default(),
                goal_producers: Default::default(),
                smallest_goal_norm: None,
                died: false,
                env_seconds: 0.0,
                env_fps: 0.0,
                decide_ms: 0.0,
                goal_age_frames: None,
                goal_age_counts: Vec::new(),
                goal_latency_ms: None,
                segments: Vec::new(),
                restarts: Vec::new(),
                refusals: Vec::new(),
                strip: None,
            },
            misses_at_start: self.env_misses,
            started_at: Instant::now(),
            strip: ChainView::new(
                self.task.strip_every,
                self.task.imaginator.every,
                self.task.imaginator.enabled,
                self.task.gif_every,
            ),
            segment: SegmentState {
                index,
                spec: spec.clone(),
                start: Box::new(*state),
                started: true,
                success_step: None,
                units: 0.0,
                outside_id: None,
            },
            last_state: Some(Box::new(*state)),
            last_goal_seq: None,
            first_rendered_ns: 0,
            rendered_ns: HashMap::new(),
            goal_ages: Vec::new(),
            goal_latencies_ms: Vec::new(),
        });
        if let Some(bar) = &self.bar {
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} {prefix} [{bar:30}] {pos}/{len} steps {per_sec} | {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            bar.set_length(u64::from(self.task.rules.episode_length.max(1)));
            bar.set_position(0);
            bar.reset_eta();
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        }
        if (state.episode > self.task.first_episode || !self.done.is_empty())
            && self.first_published_for != Some(state.episode)
        {
            // Every episode starts the schedule from its first instruction.
            self.publish_instruction(&spec.text)?;
        }
        Ok(())
    }

    /// A frame rendered under an instruction from outside the schedule opens a segment of its
    /// own; it stays in force (no switch rule) until the next instruction or the episode's end.
    fn follow_outside_instruction(&mut self, frame: &Frame) {
        let id = frame.instruction_id;
        let Some(text) = self.outside_instructions.get(&id).cloned() else {
            return;
        };
        let Some(ep) = self
            .episode
            .as_ref()
            .filter(|e| e.result.episode == frame.episode && e.segment.outside_id != Some(id))
        else {
            return;
        };
        let (index, start) = match ep.last_state.as_deref() {
            Some(state) => (ep.segment.index, Box::new(*state)),
            None => return,
        };
        self.close_segment();
        if let Some(ep) = self.episode.as_mut() {
            ep.segment = SegmentState {
                index,
                spec: InstructionSpec {
                    text,
                    frames: None,
                    achievement: None,
                    count: None,
                    until_success: false,
                },
                start,
                started: true,
                success_step: None,
                units: 0.0,
                outside_id: Some(id),
            };
        }
    }

    fn close_segment(&mut self) {
        let Some(ep) = self.episode.as_mut() else {
            return;
        };
        let Some(last) = ep.last_state.as_deref() else {
            return;
        };
        let seg = &ep.segment;
        let spec = &seg.spec;
        let task = Task::from_instruction(&spec.text);
        ep.result.segments.push(Segment {
            instruction: spec.text.clone(),
            task,
            start_step: seg.start.step,
            end_step: last.step,
            steps_to_success: seg.success_step,
            units: task.map_or(0.0, |t| t.more_units(seg.units, &seg.start, last)),
        });
    }

    fn finish_episode(&mut self) -> Result<(), RunError> {
        if self.episode.is_none() {
            return Ok(());
        }
        self.close_segment();
        let Some(mut ep) = self.episode.take() else {
            return Ok(());
        };
        ep.result.missed_actions = self.env_misses.saturating_sub(ep.misses_at_start);
        if let Some(watch) = &self.stalls {
            let now = Instant::now();
            let stalls = watch.between(ep.started_at, now);
            let windows = std::mem::take(&mut self.miss_windows);
            ep.result.machine_stalls = Some(stalls.len() as u64);
            ep.result.missed_actions_in_stalls = Some(crate::stalls::misses_in(&windows, &stalls));
            watch.forget_before(now);
        }
        ep.result.goal_age_counts = histogram(&ep.goal_ages, GOAL_AGE_BINS);
        ep.result.goal_age_frames = Spread::of(std::mem::take(&mut ep.goal_ages));
        ep.result.goal_latency_ms = Spread::of(std::mem::take(&mut ep.goal_latencies_ms));
        let name = format!("episode-{:05}", ep.result.episode);
        let strip_path = self.run_dir.join("results").join(format!("{name}.png"));
        let gif_path = strip_path.with_extension("gif");
        ep.strip.save(&strip_path, &gif_path)?;
        ep.result.strip = Some(format!("{name}.png"));
        let json = self.run_dir.join("results").join(format!("{name}.json"));
        std::fs::write(&json, serde_json::to_vec_pretty(&ep.result)?)
            .map_err(RunError::io("writing", &json))?;
        let r = &ep.result;
        let segs: Vec<String> = r
            .segments
            .iter()
            .map(|s| match s.steps_to_success {
                Some(n) => format!("{:?} ok in {n}", s.instruction),
                None => format!("{:?} not done", s.instruction),
            })
            .collect();
        if !self.log_episodes {
            self.done.push(ep.result);
            return Ok(());
        }
        self.println(&format!(
            "episode {} seed {}: {} steps, {} goals, {} missed actions, {} restarts{} | {}",
            r.episode,
            r.seed,
            r.steps,
            r.goals,
            r.missed_actions,
            r.restarts.len(),
            if r.died { ", died" } else { "" },
            segs.join("; ")
        ));
        self.done.push(ep.result);
        Ok(())
    }

    fn publish_instruction(&mut self, text: &str) -> Result<(), RunError> {
        let id = self.next_instruction_id;
        self.next_instruction_id += 1;
        let mut sample = self.ports.instructions.loan()?;
        sample
            .payload_mut()
            .fill(id, text.as_bytes(), monotonic_ns())
            .map_err(|e| RunError::Instruction(text.to_string(), e))?;
        self.ports.instructions.send(sample)?;
        Ok(())
    }

    fn update_bar(&self, supervisor: &Supervisor) {
        let (Some(bar), Some(ep)) = (&self.bar, &self.episode) else {
            return;
        };
        bar.set_prefix(format!("ep {} seed {}", ep.result.episode, ep.result.seed));
        bar.set_position(ep.result.steps);
        let restarts: u32 = supervisor.restarts().iter().map(|(_, n)| n).sum();
        bar.set_message(format!(
            "{:?} | goals {} | misses {} | restarts {restarts}",
            ep.segment.spec.text,
            ep.result.goals,
            self.env_misses.saturating_sub(ep.misses_at_start),
        ));
    }

    fn println(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_goals_with_an_embedding_count_as_goals() {
        let mut result = EpisodeResult::default();
        // SAFETY: Goal is plain old data: all-zero bytes are valid.
        let mut goal: Box<Goal> = unsafe { Box::new(std::mem::zeroed()) };
        count_goal(&mut result, &goal);
        assert_eq!(
            (result.goals, result.empty_goals),
            (0, 1),
            "an empty goal counted"
        );
        goal.dim = 32;
        count_goal(&mut result, &goal);
        assert_eq!((result.goals, result.empty_goals), (1, 1));
    }

    /// The config a process reads back from the one argument the supervisor gives it.
    fn handed<T: serde::de::DeserializeOwned>(task: &TaskFile, kind: ProcessKind, first: u64) -> T {
        let args = proc_args(task, kind, first, Path::new("run"), "test").expect("args");
        assert_eq!(args.len(), 2, "one --config and its value: {args:?}");
        assert_eq!(args[0], "--config");
        serde_json::from_str(args[1].to_str().expect("utf-8")).expect("the process parses it")
    }

    #[test]
    fn every_task_file_setting_reaches_its_process_config() {
        let task: TaskFile = toml::from_str(
            r#"
name = "t"
seed = 7
episodes = 3
record = true
sync_schedule = true
render = "crafter"
labels = true
weights_dir = "w"
[[instructions]]
text = "chop a tree"
[rules]
world_size = [80, 80]
[pacing]
mode = "real-time"
fps = 30.0
[oracle]
every = 2
horizon = 2
[policy]
kind = "policy-net"
guidance = 2.0
greedy = true
perturb = 0.25
sync_every = 5
threads = 2
[imaginator]
enabled = true
producer = "coi"
every = 4
continuous = true
threads = 2
goal_generator = "cvae"
"#,
        )
        .expect("task");
        let env: EnvBridgeConfig = handed(&task, ProcessKind::EnvBridge, 2);
        assert_eq!((env.seed, env.episodes, env.first_episode), (7, 3, 2));
        assert_eq!(env.rules.world_size, [80, 80]);
        assert_eq!(env.pacing, task.pacing);
        assert!(
            env.record_dir
                .is_some_and(|d| d.is_absolute() && d.ends_with("run/episodes"))
        );
        assert!(env.await_supervisor && env.labels && !env.guard_lava);
        assert_eq!(env.oracle, task.oracle);
        assert_eq!(env.render, coi_protocol::config::Render::Crafter);
        let policy: PolicyProcConfig = handed(&task, ProcessKind::Policy, 0);
        let PolicyPlugin::PolicyNet {
            weights,
            guidance,
            greedy,
        } = &policy.policy
        else {
            panic!("not the PolicyNet: {:?}", policy.policy);
        };
        assert!(weights.is_absolute() && weights.ends_with("w/policy_net.safetensors"));
        assert_eq!((*guidance, *greedy), (2.0, true));
        assert_eq!(
            (
                policy.seed,
                policy.perturb,
                policy.sync_every,
                policy.threads
            ),
            (7, 0.25, Some(5), 2)
        );
        let imaginator: ImaginatorProcConfig = handed(&task, ProcessKind::Imaginator, 0);
        assert_eq!(imaginator.producer, GoalProducer::Imaginator);
        assert_eq!((imaginator.every, imaginator.continuous), (4, true));
        assert_eq!((imaginator.seed, imaginator.threads), (7, 2));
        assert!(imaginator.weights_dir.is_absolute() && imaginator.weights_dir.ends_with("w"));
        assert_eq!(
            imaginator.goal_generator,
            Some(coi_protocol::config::GoalPath::Cvae)
        );
    }

    #[test]
    fn unset_settings_hand_over_the_process_defaults() {
        let task: TaskFile =
            toml::from_str("name = \"t\"\n[[instructions]]\ntext = \"a\"\n").expect("task");
        let env: EnvBridgeConfig = handed(&task, ProcessKind::EnvBridge, 0);
        assert!(
            env.record_dir.is_some(),
            "a task records unless told not to"
        );
        assert_eq!(env.chunk_steps, EnvBridgeConfig::default().chunk_steps);
        let policy: PolicyProcConfig = handed(&task, ProcessKind::Policy, 0);
        assert_eq!(policy.threads, coi_protocol::config::DEFAULT_THREADS);
        assert_eq!(
            policy.sync_timeout_ms,
            PolicyProcConfig::default().sync_timeout_ms
        );
    }

    #[test]
    fn frames_wake_the_supervisor_only_where_something_lands_on_a_frame() {
        let task = |extra: &str| -> TaskFile {
            toml::from_str(&format!(
                "name = \"t\"\n{extra}\n[[instructions]]\ntext = \"chop a tree\"\n"
            ))
            .expect("task")
        };
        assert!(
            !frames_must_wake(&task("")),
            "one instruction, nothing keyed to a frame"
        );
        assert!(frames_must_wake(&task("sync_schedule = true")));
        assert!(frames_must_wake(&task(
            "[[faults]]\nprocess = \"imaginator-proc\"\nstep = 5"
        )));
        assert!(frames_must_wake(&task(
            "[[instructions]]\ntext = \"drink water\"\nframes = 10"
        )));
        let mut random = task("");
        random.instructions.clear();
        random.random_schedule = toml::from_str("events = [\"collect_wood\"]").ok();
        assert!(random.random_schedule.is_some());
        assert!(frames_must_wake(&random));
    }

    #[test]
    fn only_a_local_imaginator_with_a_fixed_k_wakes_on_due_frames() {
        let task = |imaginator: &str| -> TaskFile {
            toml::from_str(&format!(
                "name = \"t\"\n[[instructions]]\ntext = \"chop a tree\"\n[imaginator]\n{imaginator}\n"
            ))
            .expect("task")
        };
        let fixed = task("producer = \"text-prior\"\nevery = 10");
        assert_eq!(frame_due_every(&fixed), Some(10));
        let env: EnvBridgeConfig = handed(&fixed, ProcessKind::EnvBridge, 0);
        let imaginator: ImaginatorProcConfig = handed(&fixed, ProcessKind::Imaginator, 0);
        assert_eq!(env.frame_due_every, 10);
        assert!(imaginator.wake_on_due_frames);
        for looks_at_every_frame in [
            "producer = \"coi\"\ncontinuous = true",
            "producer = \"coi\"\n[imaginator.adaptive]\nreach = 0.5\nstale = 30",
            "producer = \"python\"\nplugin = \"m:C\"",
            "enabled = false",
        ] {
            let t = task(looks_at_every_frame);
            assert_eq!(frame_due_every(&t), None, "{looks_at_every_frame}");
            let env: EnvBridgeConfig = handed(&t, ProcessKind::EnvBridge, 0);
            assert_eq!(env.frame_due_every, 0);
        }
    }
}
