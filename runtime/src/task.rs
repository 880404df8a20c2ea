//! The task file: everything one `coi run` does, in TOML.

use std::path::Path;

pub use coi_expert::ExpertConfig;
use coi_protocol::payload::{GoalProducer, ProcessKind};
use coi_world::{Pacing, Rules, Task};

use crate::error::TaskError;
use crate::supervisor::RestartPolicy;
use serde::{Deserialize, Serialize};

/// A task file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskFile {
    /// Name of the run (results go to `<out>/<name>-<time>/`).
    pub name: String,
    /// Seed of the first episode; episode e uses seed + e.
    #[serde(default)]
    pub seed: u64,
    /// Episodes to run.
    #[serde(default = "one")]
    pub episodes: u64,
    /// World rules (fields of env-bridge's `Rules`).
    #[serde(default)]
    pub rules: Rules,
    /// Pacing of the env loop.
    #[serde(default)]
    pub pacing: Pacing,
    /// The policy.
    #[serde(default)]
    pub policy: PolicySpec,
    /// The goal producer.
    #[serde(default)]
    pub imaginator: ImaginatorSpec,
    /// Instructions in order; the schedule restarts with every episode.
    #[serde(default)]
    pub instructions: Vec<InstructionSpec>,
    /// Instead of `instructions`: a random sequence of train phrasings.
    #[serde(default)]
    pub random_schedule: Option<RandomSchedule>,
    /// Index of the first episode (a resumed collection skips the episodes it has).
    #[serde(default)]
    pub first_episode: u64,
    /// Lockstep only: env-bridge waits each step until the supervisor has handled it, so that
    /// instruction switches land on the same step and a run repeats exactly (data collection).
    #[serde(default)]
    pub sync_schedule: bool,
    /// Folder of the learned weights (relative paths from the working directory).
    #[serde(default = "weights_dir")]
    pub weights_dir: std::path::PathBuf,
    /// Evaluation only: env-bridge publishes the oracle's look-ahead frames.
    #[serde(default)]
    pub oracle: Option<coi_protocol::config::OracleConfig>,
    /// DAgger: env-bridge records the scripted expert's action at every state (a privileged
    /// label the policy never sees).
    #[serde(default)]
    pub labels: bool,
    /// DAgger: env-bridge executes the expert's label where the policy would step onto lava.
    #[serde(default)]
    pub guard_lava: bool,
    /// Who draws env-bridge's frames: `"rust"` (default) or `"crafter"` (its own render, the
    /// same frames, slower; for comparison).
    #[serde(default)]
    pub render: coi_protocol::config::Render,
    /// Hosts besides this one that a process can be placed on (`imaginator.host`), by name.
    #[serde(default)]
    pub hosts: std::collections::BTreeMap<String, HostSpec>,
    /// Which CPUs each process of this host may run on.
    #[serde(default)]
    pub cpus: CpuSpec,
    /// The scheduling priority (nice) of each process of this host. Absent from a task's
    /// JSON while every level is 0, so runs stored before the table existed still match.
    #[serde(default, skip_serializing_if = "NiceSpec::is_default")]
    pub nice: NiceSpec,
    /// Restart policy of the supervised processes.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Faults to inject (tests and drills).
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// Record episodes to disk.
    #[serde(default = "yes")]
    pub record: bool,
    /// Steps between the columns of the results strip.
    #[serde(default = "strip_every")]
    pub strip_every: u64,
    /// Write `results/episode-N.gif` (frame | imagination in force), one GIF frame every n steps.
    #[serde(default)]
    pub gif_every: Option<u64>,
}

fn one() -> u64 {
    1
}
fn yes() -> bool {
    true
}
fn strip_every() -> u64 {
    25
}
/// Every event the expert can pursue.
fn expert_events() -> Vec<String> {
    Task::ALL.iter().map(|t| t.event().to_string()).collect()
}

/// Which policy plugin policy-proc runs.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpec {
    /// `expert` or `random`.
    #[serde(default)]
    pub kind: PolicyKind,
    /// Expert settings.
    #[serde(default, flatten)]
    pub expert: ExpertConfig,
    /// Synchronous baseline: wait for the goal imagined from every k-th frame.
    #[serde(default)]
    pub sync_every: Option<u64>,
    /// Share of steps replaced by bursts of random actions (data collection).
    #[serde(default)]
    pub perturb: f64,
    /// PolicyNet weights (default: `policy_net.safetensors` in the task's `weights_dir`).
    #[serde(default)]
    pub weights: Option<std::path::PathBuf>,
    /// PolicyNet classifier-free guidance scale (default: policy-proc's, the measured best).
    #[serde(default)]
    pub guidance: Option<f64>,
    /// PolicyNet: most likely action instead of sampling.
    #[serde(default)]
    pub greedy: bool,
    /// Threads of candle's kernels in policy-proc (default: `coi_protocol::config::DEFAULT_THREADS`).
    #[serde(default)]
    pub threads: Option<usize>,
}

/// Policy plugins.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyKind {
    /// Scripted expert.
    #[default]
    Expert,
    /// Random actions.
    Random,
    /// The learned PolicyNet (candle).
    PolicyNet,
}

/// Which goal producer imaginator-proc runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImaginatorSpec {
    /// Run imaginator-proc at all.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Producer plugin (`delay`: the stand-in for tests and benchmarks).
    #[serde(default)]
    pub producer: GoalProducer,
    /// Delay producer: CPU time per imagination in ms.
    #[serde(default = "delay_ms")]
    pub delay_ms: u64,
    /// Imagine at most every k frames.
    #[serde(default = "every")]
    pub every: u64,
    /// Imagine back to back.
    #[serde(default)]
    pub continuous: bool,
    /// Threads of candle's kernels in imaginator-proc (default: `coi_protocol::config::DEFAULT_THREADS`).
    #[serde(default)]
    pub threads: Option<usize>,
    /// `coi`: `"identity"` or `"cvae"` (default: what `goal_generator.json` chose).
    #[serde(default)]
    pub goal_generator: Option<coi_protocol::config::GoalPath>,
    /// `python`: the plugin class as `module:Class`, run by `python -m coi_plugins.worker` in
    /// imaginator-proc's place (see `python/coi_plugins`).
    #[serde(default)]
    pub plugin: Option<String>,
    /// Run imaginator-proc on this host of `hosts` (default: here), linked over zenoh.
    #[serde(default)]
    pub host: Option<String>,
    /// Make every imagination this many times slower (≥ 1), by sleeping after it.
    #[serde(default = "as_measured")]
    pub slowdown: f64,
    /// `coi`, `latent-diffusion`, `oracle`: imagine again when the goal is reached or stale
    /// instead of every `every` frames (which stays the horizon imagined).
    #[serde(default)]
    pub adaptive: Option<coi_protocol::config::AdaptiveRefresh>,
}

fn as_measured() -> f64 {
    1.0
}

/// Another host, reached through zenoh: its processes run in their own deployment
/// `<deployment>-<host>`, and a link process on each side carries the services between the two.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostSpec {
    /// The command that runs a program there, to which the program and its arguments are
    /// appended as separate arguments, and which must exec it, so that its pid, its exit and
    /// the signals sent to it are the program's: e.g. `["ip", "netns", "exec", "gpu"]`,
    /// `nsenter …`, a container's exec. (Plain `ssh` does not: a killed ssh leaves the program
    /// running.) The host must have this checkout at the same path.
    pub launch: Vec<String>,
    /// The zenoh endpoint where the host's end of the link listens, as reached from here
    /// (e.g. `"tcp/10.0.0.2:7447"`).
    pub endpoint: String,
    /// How long the link may stay silent before zenoh gives the session up and reconnects, ms;
    /// the remote processes' heartbeat timeout is `restart.heartbeat_timeout_ms` plus this.
    #[serde(default = "lease_ms")]
    pub lease_ms: u64,
}

/// Which CPUs the processes of this host may run on (Linux `sched_setaffinity`, applied at
/// every start and restart). An empty list leaves the process to the scheduler. On a small
/// machine the lockstep pair (env-bridge and policy-proc, which take turns) shares a CPU and
/// the imaginator keeps another: a turn handed over on the same CPU costs a context switch,
/// one handed to an idle CPU also that CPU's wake-up (`coi bench`, "Learned agent").
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CpuSpec {
    /// env-bridge's CPUs.
    pub env_bridge: Vec<usize>,
    /// policy-proc's CPUs.
    pub policy: Vec<usize>,
    /// imaginator-proc's CPUs (only where it runs here, not with `imaginator.host`).
    pub imaginator: Vec<usize>,
}

impl CpuSpec {
    /// The acting pair on `acting`, the imaginator on `imagining`.
    pub fn split(acting: usize, imagining: usize) -> Self {
        Self {
            env_bridge: vec![acting],
            policy: vec![acting],
            imaginator: vec![imagining],
        }
    }

    /// Each pinned process with its key and CPUs.
    pub fn pins(&self) -> [(ProcessKind, &'static str, &[usize]); 3] {
        [
            (ProcessKind::EnvBridge, "env_bridge", &self.env_bridge),
            (ProcessKind::Policy, "policy", &self.policy),
            (ProcessKind::Imaginator, "imaginator", &self.imaginator),
        ]
    }
}

/// The nice level of each process of this host (Linux `setpriority`, applied at every start
/// and restart; 0: the level `coi` runs at). On a machine with as many cores as processes
/// that compete, a higher level for the imaginator leaves the acting pair the CPU first
/// whenever both want it, e.g. while a restarted imaginator loads its model.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NiceSpec {
    /// env-bridge's nice level.
    pub env_bridge: i32,
    /// policy-proc's nice level.
    pub policy: i32,
    /// imaginator-proc's nice level (only where it runs here, not with `imaginator.host`).
    pub imaginator: i32,
}

impl NiceSpec {
    /// Every process at 0.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Each process with its key and nice level.
    pub fn levels(&self) -> [(ProcessKind, &'static str, i32); 3] {
        [
            (ProcessKind::EnvBridge, "env_bridge", self.env_bridge),
            (ProcessKind::Policy, "policy", self.policy),
            (ProcessKind::Imaginator, "imaginator", self.imaginator),
        ]
    }
}

/// The CPUs this process may run on (its own affinity, which its children inherit).
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is the empty set; sched_getaffinity fills it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    let ok = unsafe { libc::sched_getaffinity(0, std::mem::size_of_val(&set), &mut set) } == 0;
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: `cpu` is below CPU_SETSIZE.
        .filter(|&cpu| ok && unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect()
}

fn lease_ms() -> u64 {
    10_000
}

fn delay_ms() -> u64 {
    100
}
fn every() -> u64 {
    25
}

impl Default for ImaginatorSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            producer: GoalProducer::Delay,
            delay_ms: delay_ms(),
            every: every(),
            continuous: false,
            threads: None,
            goal_generator: None,
            plugin: None,
            host: None,
            slowdown: as_measured(),
            adaptive: None,
        }
    }
}

/// One instruction of the schedule and when it gives way to the next.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstructionSpec {
    /// The text (1..=256 bytes of UTF-8; checked before the run starts).
    pub text: String,
    /// Switch after this many frames.
    #[serde(default)]
    pub frames: Option<u64>,
    /// Switch once this achievement counter rose by `count` during the instruction.
    #[serde(default)]
    pub achievement: Option<String>,
    /// With `achievement`: how many (default 1).
    #[serde(default)]
    pub count: Option<u32>,
    /// Switch once the instruction's task succeeded (see `coi_world::Task`).
    #[serde(default)]
    pub until_success: bool,
}

/// A random instruction sequence: each instruction is a random train phrasing of a random
/// event, in force until its task succeeds or `timeout` frames pass.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomSchedule {
    /// Events to draw from (default: every task the expert knows).
    #[serde(default = "expert_events")]
    pub events: Vec<String>,
    /// Frames before an unfinished instruction gives way.
    #[serde(default = "timeout")]
    pub timeout: u64,
    /// Seed of the draws (mixed with the episode index).
    #[serde(default)]
    pub seed: u64,
}

impl Default for RandomSchedule {
    fn default() -> Self {
        Self {
            events: expert_events(),
            timeout: timeout(),
            seed: 0,
        }
    }
}

fn weights_dir() -> std::path::PathBuf {
    "models/weights".into()
}

fn timeout() -> u64 {
    150
}

/// A fault to inject: signal a process when the env reaches a step.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// `env-bridge`, `policy-proc` or `imaginator-proc`.
    pub process: String,
    /// Episode in which to inject it.
    #[serde(default)]
    pub episode: u64,
    /// Step at (or after) which to inject it: once the session has seen that step's frame.
    pub step: u64,
    /// Also wait until the process is back from an earlier fault: a restarted `policy-proc` or
    /// `imaginator-proc` has published its first output. A drill of repeated kills then tests
    /// recovery however fast the env steps; without it, a kill may strike a process still
    /// starting.
    #[serde(default)]
    pub after_recovery: bool,
}

impl TaskFile {
    /// A task named `name` with every other key at its default (the same defaults a task file
    /// gets), for experiments that build their tasks as typed values; it has no instructions
    /// yet, so `check` refuses it until it gets some (or a random schedule).
    pub fn with_defaults(name: impl Into<String>) -> Result<Self, TaskError> {
        serde_json::from_value(serde_json::json!({"name": name.into(), "instructions": []}))
            .map_err(TaskError::Defaults)
    }

    /// Reads and checks a task file.
    pub fn load(path: &Path) -> Result<Self, TaskError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| TaskError::Read(path.to_path_buf(), e))?;
        let task: TaskFile =
            toml::from_str(&text).map_err(|e| TaskError::Parse(path.to_path_buf(), e))?;
        task.check()
            .map_err(|e| TaskError::Check(path.to_path_buf(), Box::new(e)))?;
        Ok(task)
    }

    /// Refuses what cannot run: invalid instructions, unknown processes.
    pub fn check(&self) -> Result<(), TaskError> {
        if self.instructions.is_empty() && self.random_schedule.is_none() {
            return Err(TaskError::NoInstructions);
        }
        if let Some(random) = &self.random_schedule {
            let phrasings = coi_world::Phrasings::builtin()?;
            if let Some(event) = random
                .events
                .iter()
                .find(|e| phrasings.of(e).is_none_or(|p| p.train.is_empty()))
            {
                return Err(TaskError::NoPhrasing(event.clone()));
            }
        }
        for (i, ins) in self.instructions.iter().enumerate() {
            coi_protocol::payload::Instruction::validate(ins.text.as_bytes()).map_err(
                |source| TaskError::Instruction {
                    index: i + 1,
                    text: ins.text.clone(),
                    source,
                },
            )?;
        }
        let python = self.imaginator.producer == GoalProducer::Python;
        if python != self.imaginator.plugin.is_some() {
            return Err(TaskError::Plugin);
        }
        let slowdown = self.imaginator.slowdown;
        // The Python worker has no such knob.
        if !(slowdown >= 1.0 && slowdown.is_finite()) || (slowdown > 1.0 && python) {
            return Err(TaskError::Slowdown(slowdown));
        }
        if let Some(a) = self.imaginator.adaptive {
            // The producers whose goals are φ of a frame, so that φ of the newest frame can be
            // held against them.
            let has_phi = matches!(
                self.imaginator.producer,
                GoalProducer::Imaginator | GoalProducer::LatentDiffusion | GoalProducer::Oracle
            );
            let valid = a.reach > 0.0 && a.reach < 1.0 && a.stale >= 1;
            if !has_phi || !valid || self.imaginator.continuous {
                return Err(TaskError::Adaptive);
            }
        }
        if let Some(host) = &self.imaginator.host {
            let spec = self
                .hosts
                .get(host)
                .ok_or_else(|| TaskError::UnknownHost(host.clone()))?;
            let valid_name = (1..=16).contains(&host.len())
                && host.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-');
            if !valid_name || spec.launch.is_empty() || spec.endpoint.is_empty() {
                return Err(TaskError::Host(host.clone()));
            }
        }
        let allowed = allowed_cpus();
        for (kind, process, cpus) in self.cpus.pins() {
            let remote = kind == ProcessKind::Imaginator && self.imaginator.host.is_some();
            let detail = if remote && !cpus.is_empty() {
                "pins a process that runs on another host".to_string()
            } else if let Some(cpu) = cpus.iter().find(|c| !allowed.contains(c)) {
                format!("CPU {cpu} is not one this process may run on ({allowed:?})")
            } else {
                continue;
            };
            return Err(TaskError::Cpus { process, detail });
        }
        for (kind, process, level) in self.nice.levels() {
            let remote = kind == ProcessKind::Imaginator && self.imaginator.host.is_some();
            let detail = if remote && level != 0 {
                "sets the level of a process that runs on another host".to_string()
            } else if !(-20..=19).contains(&level) {
                format!("{level} is not a nice level (-20 to 19)")
            } else {
                continue;
            };
            return Err(TaskError::Nice { process, detail });
        }
        if let Some(fault) = self
            .faults
            .iter()
            .find(|f| coi_protocol::payload::ProcessKind::from_name(&f.process).is_none())
        {
            return Err(TaskError::UnknownProcess(fault.process.clone()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use serde_json::Value;

    use super::*;

    /// A task file with every table present and only the required keys set.
    const MINIMAL: &str = r#"
name = "REQUIRED"
[[instructions]]
text = "REQUIRED"
[random_schedule]
[oracle]
every = 0
horizon = 0
[[faults]]
process = "REQUIRED"
step = 0
[hosts."<name>"]
launch = ["REQUIRED"]
endpoint = "REQUIRED"
"#;

    /// Keys without a default: the value `MINIMAL` gives them is a placeholder.
    const REQUIRED: [&str; 8] = [
        "name",
        "hosts.<name>.launch",
        "hosts.<name>.endpoint",
        "instructions[].text",
        "oracle.every",
        "oracle.horizon",
        "faults[].process",
        "faults[].step",
    ];

    fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, String>) {
        let join = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        match v {
            Value::Object(m) if !m.is_empty() && !prefix.ends_with("start_inventory") => {
                for (k, x) in m {
                    flatten(&join(k), x, out);
                }
            }
            Value::Array(a) if a.first().is_some_and(Value::is_object) => {
                flatten(&format!("{prefix}[]"), &a[0], out);
            }
            _ => {
                let shown = match v {
                    _ if REQUIRED.contains(&prefix) => "required".to_string(),
                    Value::Null => "unset".to_string(),
                    other => format!("`{other}`"),
                };
                out.insert(prefix.to_string(), shown);
            }
        }
    }

    /// Every key of a task file with its default, from the types themselves.
    fn keys_and_defaults() -> BTreeMap<String, String> {
        let mut out = BTreeMap::new();
        let task: TaskFile = toml::from_str(MINIMAL).expect("the minimal task file parses");
        flatten("", &serde_json::to_value(&task).expect("json"), &mut out);
        // `[nice]` leaves the JSON while every level is at its default.
        let nice = serde_json::to_value(NiceSpec::default()).expect("json");
        flatten("nice", &nice, &mut out);
        // The other pacing mode's keys exist only when it is chosen.
        let real_time = format!("{MINIMAL}\n[pacing]\nmode = \"real-time\"\nfps = 20.0\n");
        let task: TaskFile = toml::from_str(&real_time).expect("real-time parses");
        let mut alt = BTreeMap::new();
        flatten("", &serde_json::to_value(&task).expect("json"), &mut alt);
        for (k, _) in alt {
            out.entry(k)
                .or_insert_with(|| "required (real-time)".into());
        }
        out
    }

    /// A task file that `check` accepts, with `extra` appended.
    fn checked(extra: &str) -> anyhow::Result<TaskFile> {
        let text = format!("name = \"t\"\n{extra}");
        let task: TaskFile = toml::from_str(&text)?;
        task.check()?;
        Ok(task)
    }

    #[test]
    fn loading_says_which_step_refused_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let missing = dir.path().join("missing.toml");
        assert!(matches!(TaskFile::load(&missing), Err(TaskError::Read(p, _)) if p == missing));
        let garbled = dir.path().join("garbled.toml");
        std::fs::write(&garbled, "name = ").expect("write");
        assert!(matches!(TaskFile::load(&garbled), Err(TaskError::Parse(p, _)) if p == garbled));
        let empty = dir.path().join("empty.toml");
        std::fs::write(&empty, "name = \"t\"\n").expect("write");
        match TaskFile::load(&empty) {
            Err(TaskError::Check(p, inner)) => {
                assert_eq!(p, empty);
                assert!(matches!(*inner, TaskError::NoInstructions), "{inner}");
            }
            other => panic!("a task without instructions loaded: {other:?}"),
        }
    }

    #[test]
    fn a_task_that_can_run_passes_the_checks() {
        let task = checked("[[instructions]]\ntext = \"chop a tree\"\nframes = 10\n")
            .expect("a plain instruction list runs");
        assert_eq!(task.instructions.len(), 1);
        checked("[random_schedule]\nevents = [\"collect_wood\"]\n")
            .expect("a random schedule alone runs");
    }

    #[test]
    fn the_checks_refuse_what_cannot_run_and_say_what() {
        let refusal = |extra: &str| {
            format!(
                "{:#}",
                checked(extra).expect_err(&format!("accepted: {extra}"))
            )
        };
        assert!(refusal("").contains("no instructions"));
        assert!(refusal("[random_schedule]\nevents = [\"fly\"]\n").contains("event \"fly\""));
        let long = "x".repeat(257);
        assert!(
            refusal(&format!("[[instructions]]\ntext = \"{long}\"\n")).contains("instruction 1")
        );
        assert!(refusal("[[instructions]]\ntext = \"\"\n").contains("instruction 1"));
        let unknown_process =
            "[[instructions]]\ntext = \"a\"\n[[faults]]\nprocess = \"env-brigde\"\nstep = 3\n";
        assert!(refusal(unknown_process).contains("unknown process \"env-brigde\""));
        let python = "[[instructions]]\ntext = \"a\"\n[imaginator]\nproducer = \"python\"\n";
        assert!(refusal(python).contains("plugin"));
        let plugin = "[[instructions]]\ntext = \"a\"\n[imaginator]\nplugin = \"m:C\"\n";
        assert!(refusal(plugin).contains("plugin"));
        let nowhere = "[[instructions]]\ntext = \"a\"\n[imaginator]\nhost = \"gpu\"\n";
        assert!(refusal(nowhere).contains("not in [hosts]"));
        let host = |name: &str, launch: &str| {
            format!(
                "{nowhere}[hosts.{name}]\nlaunch = [{launch}]\nendpoint = \"tcp/10.0.0.2:7447\"\n"
            )
        };
        assert!(refusal(&host("gpu", "")).contains("launch command"));
        assert!(refusal(&host("g_pu", "\"ssh\"").replace("\"gpu\"", "\"g_pu\"")).contains("name"));
        let remote = host("gpu", "\"ip\", \"netns\", \"exec\", \"b\"");
        checked(&remote).expect("an imaginator on a described host runs");
        let adaptive = |producer: &str| {
            format!(
                "[[instructions]]\ntext = \"a\"\n[imaginator]\nproducer = \"{producer}\"\nadaptive = {{ reach = 0.5, stale = 20 }}\n"
            )
        };
        assert!(refusal(&adaptive("text-prior")).contains("imaginator.adaptive"));
        checked(&adaptive("coi")).expect("coi refreshes adaptively");
        let pinned_remote = format!("{remote}[cpus]\nimaginator = [0]\n");
        assert!(refusal(&pinned_remote).contains("cpus.imaginator: pins a process"));
        let cpu = allowed_cpus()[0];
        let pinned = format!("[[instructions]]\ntext = \"a\"\n[cpus]\npolicy = [{cpu}]\n");
        checked(&pinned).expect("a CPU this process may run on");
        let absent = "[[instructions]]\ntext = \"a\"\n[cpus]\nenv_bridge = [100000]\n";
        assert!(refusal(absent).contains("cpus.env_bridge: CPU 100000 is not"));
        let nice_remote = format!("{remote}[nice]\nimaginator = 10\n");
        assert!(refusal(&nice_remote).contains("nice.imaginator: sets the level of a process"));
        let niced = checked("[[instructions]]\ntext = \"a\"\n[nice]\nimaginator = 10\n")
            .expect("a nice level in range");
        assert_eq!(niced.nice.imaginator, 10);
        let out_of_range = "[[instructions]]\ntext = \"a\"\n[nice]\npolicy = 20\n";
        assert!(refusal(out_of_range).contains("nice.policy: 20 is not a nice level"));
        // A misspelt key is refused by the parser, not ignored.
        assert!(refusal("[[instructions]]\ntext = \"a\"\nframs = 3\n").contains("frams"));
    }

    #[test]
    fn every_committed_task_file_loads_and_passes_its_checks() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tasks");
        let mut checked = 0;
        for entry in std::fs::read_dir(&dir).expect("tasks/") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "toml") {
                let task = TaskFile::load(&path).unwrap_or_else(|e| panic!("{e:#}"));
                task.check()
                    .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                checked += 1;
            }
        }
        assert!(
            checked >= 7,
            "only {checked} task files in {}",
            dir.display()
        );
    }

    #[test]
    fn the_task_file_reference_lists_every_key_with_its_default() {
        let doc = include_str!("../../docs/task-file.md");
        // Rows of the reference: | `key` | default | meaning |
        let rows: BTreeMap<String, String> = doc
            .lines()
            .filter_map(|l| {
                let cells: Vec<&str> = l.split('|').map(str::trim).collect();
                let key = cells.get(1)?.strip_prefix('`')?.strip_suffix('`')?;
                Some((key.to_string(), cells.get(2)?.to_string()))
            })
            .collect();
        let want = keys_and_defaults();
        let missing: Vec<_> = want.keys().filter(|k| !rows.contains_key(*k)).collect();
        let stale: Vec<_> = rows.keys().filter(|k| !want.contains_key(*k)).collect();
        assert!(
            missing.is_empty() && stale.is_empty(),
            "docs/task-file.md: keys missing {missing:?}, keys that no longer exist {stale:?}"
        );
        for (key, default) in &want {
            assert_eq!(
                &rows[key], default,
                "docs/task-file.md: the default of `{key}`"
            );
        }
    }
}
