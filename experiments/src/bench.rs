//! `coi bench`: throughput and latency figures measured side by side in one run. It prints
//! figures and asserts nothing about timing.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use coi_protocol::clock::monotonic_ns;
use coi_protocol::config::{EnvBridgeConfig, PolicyPlugin, PolicyProcConfig, Render};
use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::iceoryx2::waitset::WaitSetRunResult;
use coi_protocol::{Deployment, Role};
use coi_world::{Pacing, Rules};

use crate::eval::{EvalConfig, EvalTask, Method};
use coi_dataset::EVALUATION_SEEDS;
use coi_runtime::results::EpisodeResult;
use coi_runtime::session::{self, RunOptions};
use coi_runtime::task::{CpuSpec, HostSpec, TaskFile};
use coi_runtime::two_hosts::{REMOTE_ADDR, TwoHosts};

/// Episodes of each learned-agent run: the first is reported apart (fresh processes).
const LEARNED_EPISODES: u64 = 4;

/// Sizes of the benchmark.
#[derive(Debug, Clone, Copy)]
pub struct BenchConfig {
    /// Raw Crafter steps.
    pub raw_steps: u64,
    /// Steps per pipeline episode.
    pub pipeline_steps: u32,
    /// Frames per transport measurement.
    pub frames: u64,
}

/// The sections of `coi bench`, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Section {
    /// Crafter's steps in one process, Rust render against Crafter's.
    Raw,
    /// The learned agent against the in-process limit.
    Learned,
    /// Asynchronous against synchronous imagination.
    Acting,
    /// The cost of `coi watch`.
    Watch,
    /// imaginator-proc on a second host.
    Link,
    /// Per-frame transport latency, iceoryx2 against a Unix socket.
    Transport,
}

/// One section's measurement.
type Measure = fn(BenchConfig, &Path) -> anyhow::Result<()>;

/// Runs the measurements of `sections` (every one if empty) and prints the figures.
pub fn bench(config: BenchConfig, sections: &[Section], bin_dir: &Path) -> anyhow::Result<()> {
    println!(
        "coi bench on {} cores",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let runs = |s: Section| sections.is_empty() || sections.contains(&s);
    let all: [(Section, Measure); 6] = [
        (Section::Raw, raw_crafter),
        (Section::Learned, learned_agent),
        (Section::Acting, acting_rate),
        (Section::Watch, live_view_cost),
        (Section::Link, across_a_link),
        (Section::Transport, transport),
    ];
    for (section, measure) in all {
        if runs(section) {
            measure(config, bin_dir)?;
        }
    }
    Ok(())
}

/// The learned agent with imaginator-proc on a second host against the same run on one host:
/// the hosts are two network namespaces joined by a veth pair (`coi_runtime::two_hosts`), the
/// link is zenoh's (`coi_plugins.link`), and both runs act from the first namespace.
fn across_a_link(config: BenchConfig, bin_dir: &Path) -> anyhow::Result<()> {
    println!(
        "\n## Across a link: imaginator-proc on a second host (network namespace, veth, zenoh) against one host, \"{}\", PolicyNet",
        EvalTask::Wood.instruction()
    );
    let hosts = match TwoHosts::create(&format!("{}b", std::process::id())) {
        Ok(hosts) => hosts,
        Err(e) => {
            println!("not measured: {e} (network namespaces need root)");
            return Ok(());
        }
    };
    println!(
        "Goal latency: from the render of a goal's source frame to the goal's arrival at the supervisor on the acting host (its clock). Goal age: frames between a goal's source frame and each action that followed it. Lockstep rows: the second of 2 episodes (the first has fresh processes); real-time: one episode."
    );
    println!(
        "| goal producer | pacing | imaginator on | steps | steady frames/s | goal latency p50 / p99, ms | goal age p50 / p99, frames | goals | added latency p50, ms |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let out_dir = std::env::temp_dir().join(format!("coi-bench-link-{}", std::process::id()));
    let real_time = Pacing::RealTime { fps: 30.0 };
    let rows = [
        (Method::TextPrior, None),
        (Method::Coi, None),
        (Method::Coi, Some(real_time)),
    ];
    for (row, (method, pacing)) in rows.into_iter().enumerate() {
        let mut local_p50 = None;
        for remote in [false, true] {
            let mut task = learned_task(config, EvalTask::Wood, method)?;
            task.episodes = 2;
            if let Some(pacing) = pacing {
                task.pacing = pacing;
                task.episodes = 1;
                task.rules.episode_length = 450;
            }
            if remote {
                let host = HostSpec {
                    launch: hosts.launch_remote(),
                    endpoint: format!("tcp/{REMOTE_ADDR}:7447"),
                    lease_ms: 10_000,
                };
                task.hosts.insert("gpu".into(), host);
                task.imaginator.host = Some("gpu".into());
            }
            let deployment = format!("benchx{}-{row}-{remote}", std::process::id());
            let episode = run_on(&hosts.launch_local(), &task, &out_dir, &deployment, bin_dir)?;
            let spread = |key: &str| {
                let s = &episode[key];
                (
                    s["p50"].as_f64().unwrap_or(f64::NAN),
                    s["p99"].as_f64().unwrap_or(f64::NAN),
                )
            };
            let (latency, age) = (spread("goal_latency_ms"), spread("goal_age_frames"));
            let added = match local_p50 {
                None => {
                    local_p50 = Some(latency.0);
                    "".to_string()
                }
                Some(here) => format!("{:.2}", latency.0 - here),
            };
            let died = if episode["died"].as_bool() == Some(true) {
                " (died)"
            } else {
                ""
            };
            println!(
                "| {} | {} | {} | {}{died} | {:.0} | {:.2} / {:.2} | {:.0} / {:.0} | {} | {added} |",
                method.slug(),
                if pacing.is_some() {
                    "real time, 30 frames/s"
                } else {
                    "lockstep"
                },
                if remote {
                    "the second host"
                } else {
                    "the acting host"
                },
                episode["steps"],
                episode["env_fps"].as_f64().unwrap_or(f64::NAN),
                latency.0,
                latency.1,
                age.0,
                age.1,
                episode["goals"],
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out_dir);
    Ok(())
}

/// Runs `task` with `coi run` through the command prefix `launch` and returns its last
/// episode's results (as `summary.json` has them).
fn run_on(
    launch: &[String],
    task: &TaskFile,
    out_dir: &Path,
    deployment: &str,
    bin_dir: &Path,
) -> anyhow::Result<serde_json::Value> {
    let run_out = out_dir.join(deployment);
    std::fs::create_dir_all(&run_out).with_context(|| format!("creating {}", run_out.display()))?;
    let task_path = run_out.join("task.toml");
    std::fs::write(&task_path, toml::to_string(task)?)
        .with_context(|| format!("writing {}", task_path.display()))?;
    let (program, prefix) = launch.split_first().context("no launch command")?;
    let output = Command::new(program)
        .args(prefix)
        .arg(bin_dir.join("coi"))
        .args(["run", "--quiet", "--deployment", deployment, "--out"])
        .arg(&run_out)
        .arg(&task_path)
        .stdin(Stdio::null())
        .output()
        .context("starting coi run")?;
    anyhow::ensure!(
        output.status.success(),
        "coi run {deployment} ended with {}:\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = std::fs::read_dir(&run_out)?
        .filter_map(Result::ok)
        .map(|e| e.path().join("summary.json"))
        .find(|p| p.is_file())
        .context("the run wrote no summary.json")?;
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(&summary)?)?;
    if let Some(failure) = summary["failure"].as_str() {
        anyhow::bail!("benchmark run failed: {failure}");
    }
    summary["episodes"]
        .as_array()
        .and_then(|e| e.last())
        .cloned()
        .context("the run produced no episode")
}

/// Pairs of runs with and without the live view, alternating.
const LIVE_VIEW_PAIRS: usize = 3;

/// The learned agent's steady rate with and without `coi watch` attached and a browser-like
/// client fetching its page's state and three images every 250 ms.
fn live_view_cost(config: BenchConfig, bin_dir: &Path) -> anyhow::Result<()> {
    let task = EvalTask::Wood;
    println!(
        "\n## The live view's cost: PolicyNet + text prior, lockstep, \"{}\", steady frames/s ({LIVE_VIEW_PAIRS} alternating pairs of {LEARNED_EPISODES}-episode runs)",
        task.instruction()
    );
    println!(
        "| pair | without coi watch | with coi watch and a page polling it 4×/s | with/without |"
    );
    println!("|---|---|---|---|");
    let out_dir = std::env::temp_dir().join(format!("coi-bench-watch-{}", std::process::id()));
    let (mut without, mut with) = (Vec::new(), Vec::new());
    for pair in 0..LIVE_VIEW_PAIRS {
        let mut row = [0.0; 2];
        for (i, watched) in [false, true].into_iter().enumerate() {
            let task_file = learned_task(config, task, Method::TextPrior)?;
            let deployment = format!("benchw{}-{pair}-{watched}", std::process::id());
            let viewer = watched
                .then(|| LiveViewer::start(bin_dir, &deployment))
                .transpose()?;
            let episodes = run_episodes(task_file, &out_dir, deployment, bin_dir)?;
            if let Some(viewer) = viewer {
                viewer.finish()?;
            }
            let steady = episodes.get(1..).unwrap_or_default();
            let steps: f64 = steady.iter().map(|e| e.steps as f64).sum();
            let seconds: f64 = steady.iter().map(|e| e.env_seconds).sum();
            row[i] = steps / seconds.max(1e-9);
        }
        println!(
            "| {} | {:.0} | {:.0} | {:.3} |",
            pair + 1,
            row[0],
            row[1],
            row[1] / row[0].max(1e-9)
        );
        without.push(row[0]);
        with.push(row[1]);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "| mean | {:.0} | {:.0} | {:.3} |",
        mean(&without),
        mean(&with),
        mean(&with) / mean(&without).max(1e-9)
    );
    let _ = std::fs::remove_dir_all(&out_dir);
    Ok(())
}

/// `coi watch` on a deployment and a client polling its page as the page itself does.
struct LiveViewer {
    watch: std::process::Child,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    client: std::thread::JoinHandle<()>,
}

impl LiveViewer {
    fn start(bin_dir: &Path, deployment: &str) -> anyhow::Result<Self> {
        let mut watch = Command::new(bin_dir.join("coi"))
            .args(["watch", deployment, "--addr", "127.0.0.1:0"])
            .stderr(Stdio::piped())
            .spawn()
            .context("starting coi watch")?;
        let stderr = watch.stderr.take().context("coi watch's stderr")?;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stopped = std::sync::Arc::clone(&stop);
        // The URL comes once the deployment exists, i.e. after the run below has started.
        let client = std::thread::spawn(move || {
            let mut lines = BufReader::new(stderr).lines();
            let Some(addr) = lines.next().and_then(Result::ok).and_then(|line| {
                let rest = line.split("http://").nth(1)?;
                Some(rest.split('/').next()?.to_string())
            }) else {
                return;
            };
            while !stopped.load(std::sync::atomic::Ordering::Relaxed) {
                for path in [
                    "/state.json",
                    "/frame.png",
                    "/source.png",
                    "/imagination.png",
                ] {
                    let _ = http_get(&addr, path);
                }
                std::thread::sleep(Duration::from_millis(250));
            }
        });
        Ok(Self {
            watch,
            stop,
            client,
        })
    }

    /// Waits for `coi watch` to leave with its deployment (it does within a few seconds).
    fn finish(mut self) -> anyhow::Result<()> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let deadline = Instant::now() + Duration::from_secs(10);
        while self.watch.try_wait()?.is_none() {
            if Instant::now() >= deadline {
                self.watch.kill()?;
                anyhow::bail!("coi watch outlived its deployment");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.client.join();
        Ok(())
    }
}

fn http_get(addr: &str, path: &str) -> std::io::Result<usize> {
    let mut stream = std::net::TcpStream::connect(addr)?;
    write!(stream, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n")?;
    let mut body = Vec::new();
    stream.read_to_end(&mut body)
}

/// One in-process run of env-bridge's `--bench-steps`: its JSON figures.
fn raw_run(
    bin_dir: &Path,
    steps: u64,
    rules: &Rules,
    crafter_render: bool,
) -> anyhow::Result<serde_json::Value> {
    let config = EnvBridgeConfig {
        seed: 1,
        rules: rules.clone(),
        render: if crafter_render {
            Render::Crafter
        } else {
            Render::Rust
        },
        ..EnvBridgeConfig::default()
    };
    let mut command = Command::new(bin_dir.join("env-bridge"));
    command.args(["--bench-steps", &steps.to_string()]);
    command.args(["--config", &serde_json::to_string(&config)?]);
    figures(command, "env-bridge")
}

/// Runs a process's in-process benchmark mode and parses the JSON it prints.
fn figures(mut command: Command, name: &str) -> anyhow::Result<serde_json::Value> {
    let out = command
        .output()
        .with_context(|| format!("starting {name}'s benchmark"))?;
    anyhow::ensure!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).with_context(|| format!("parsing {name}'s figures"))
}

/// Steps per second of one in-process run.
fn raw_steps(
    bin_dir: &Path,
    steps: u64,
    rules: &Rules,
    crafter_render: bool,
) -> anyhow::Result<f64> {
    raw_run(bin_dir, steps, rules, crafter_render)?["steps_per_s"]
        .as_f64()
        .context("env-bridge printed no steps_per_s")
}

fn raw_crafter(config: BenchConfig, bin_dir: &Path) -> anyhow::Result<()> {
    println!("\n## Raw Crafter, in-process (step + frame + state, no IPC, no recording)");
    println!(
        "| rules | Crafter render, steps/s | Rust render, steps/s | Rust/Crafter | share of a Crafter-rendered step saved |"
    );
    println!("|---|---|---|---|---|");
    let evaluation = Rules::evaluation();
    let stock = Rules {
        episode_length: 0,
        ..Rules::default()
    };
    for (name, rules) in [("evaluation", evaluation), ("stock (day and night)", stock)] {
        let crafter = raw_steps(bin_dir, config.raw_steps, &rules, true)?;
        let rust = raw_steps(bin_dir, config.raw_steps, &rules, false)?;
        // Same world work either way: the time a Crafter-rendered step saves is its render's.
        let share = 1.0 - crafter / rust;
        println!(
            "| {name} | {crafter:.0} | {rust:.0} | {:.2}× | {:.0}% |",
            rust / crafter,
            100.0 * share
        );
    }
    Ok(())
}

/// The in-process figures of a learned-agent frame: each part measured alone (ms per env step,
/// of it the Rust render, and per PolicyNet act: mean, p50, p99), and the two taking turns in
/// one process (`in-process-agent`: the agent with no processes between its parts).
#[derive(Debug, Clone, Copy)]
struct Alone {
    env: f64,
    render: f64,
    policy: f64,
    policy_p50: f64,
    policy_p99: f64,
    /// The in-process agent's frames/s.
    agent: f64,
    /// Its ms per frame in the env step and in the PolicyNet.
    agent_env: f64,
    agent_policy: f64,
}

impl Alone {
    fn measure(
        config: BenchConfig,
        bin_dir: &Path,
        rules: &Rules,
        goal: bool,
    ) -> anyhow::Result<Self> {
        let env = raw_run(bin_dir, config.raw_steps, rules, false)?;
        let steps = env["steps"].as_f64().unwrap_or(1.0).max(1.0);
        let policy = PolicyProcConfig {
            policy: PolicyPlugin::policy_net(),
            ..PolicyProcConfig::default()
        };
        let mut command = Command::new(bin_dir.join("policy-proc"));
        command.args(["--bench-frames", "1000"]);
        command.args(["--config", &serde_json::to_string(&policy)?]);
        let alone = figures(command, "policy-proc")?;
        let env_config = EnvBridgeConfig {
            seed: 1,
            rules: rules.clone(),
            render: Render::Rust,
            ..EnvBridgeConfig::default()
        };
        let mut command = Command::new(bin_dir.join("in-process-agent"));
        command.args(["--steps", &config.raw_steps.to_string()]);
        command.args(["--env", &serde_json::to_string(&env_config)?]);
        command.args(["--policy", &serde_json::to_string(&policy)?]);
        if goal {
            command.arg("--goal");
        }
        let agent = figures(command, "in-process-agent")?;
        let ms = |v: &serde_json::Value, key: &str| v[key].as_f64().unwrap_or(0.0);
        Ok(Self {
            env: 1e3 * ms(&env, "seconds") / steps,
            render: 1e3 * ms(&env, "rust_render_s") / steps,
            policy: ms(&alone, "mean_ms"),
            policy_p50: ms(&alone, "p50_ms"),
            policy_p99: ms(&alone, "p99_ms"),
            agent: ms(&agent, "frames_per_s"),
            agent_env: ms(&agent, "env_ms"),
            agent_policy: ms(&agent, "policy_ms"),
        })
    }

    /// The mean of two measurements (before and after a producer's runs).
    fn mean(&self, other: &Self) -> Self {
        let m = |a: f64, b: f64| (a + b) / 2.0;
        Self {
            env: m(self.env, other.env),
            render: m(self.render, other.render),
            policy: m(self.policy, other.policy),
            policy_p50: m(self.policy_p50, other.policy_p50),
            policy_p99: m(self.policy_p99, other.policy_p99),
            agent: m(self.agent, other.agent),
            agent_env: m(self.agent_env, other.agent_env),
            agent_policy: m(self.agent_policy, other.agent_policy),
        }
    }

    /// 1 / (t_env + t_policy) with each part alone, frames/s: no cache is shared.
    fn parts(&self) -> f64 {
        1e3 / (self.env + self.policy)
    }
}

/// The learned agent's bench run: `method` on `task` as `coi eval` runs it, for
/// [`LEARNED_EPISODES`] episodes on the first evaluation seed, not recorded.
fn learned_task(config: BenchConfig, task: EvalTask, method: Method) -> anyhow::Result<TaskFile> {
    let cfg = EvalConfig {
        tasks: vec![task],
        methods: vec![method],
        seeds: 1,
        first_seed: EVALUATION_SEEDS.start,
        steps: config.pipeline_steps,
        every: crate::eval::EVERY,
        oracle_every: None,
        // The pipeline it times, at one k for every producer.
        coi_every: None,
        guidance: coi_protocol::config::DEFAULT_GUIDANCE,
        labels: false,
        guard_lava: false,
        held_out: false,
        // The bench times the deployment's pipeline: goals never hold the policy.
        synchronous: false,
    };
    let mut task_file = crate::eval::task_file(&cfg, task, method, Path::new("models/weights"))?;
    task_file.record = false;
    task_file.episodes = LEARNED_EPISODES;
    Ok(task_file)
}

/// The learned agent through the runtime (lockstep: env-bridge, policy-proc with the
/// PolicyNet, imaginator-proc with a goal producer) against the in-process limit: the same
/// agent in one process, env step and PolicyNet act taking turns on one thread, so each finds
/// the caches the other left, as they do in the pipeline; 1 / (t_env + t_policy) of the parts
/// measured alone is shown beside it. Both are measured just before and just after each
/// producer's runs (both placements), and their mean makes those rows' limit: the machine's
/// speed drifts within minutes, so a limit measured once for all rows would be compared with
/// runs at other speeds.
fn learned_agent(config: BenchConfig, bin_dir: &Path) -> anyhow::Result<()> {
    let task = EvalTask::Wood;
    let rules = task.rules(config.pipeline_steps);
    println!(
        "\n## Learned agent: PolicyNet + goal producer, lockstep, \"{}\" ({} steps, no recording)",
        task.instruction(),
        config.pipeline_steps
    );
    println!(
        "Each producer runs {LEARNED_EPISODES} episodes in one deployment: the first (fresh processes, cold caches) apart, the rest as the steady rate. The limit is the in-process agent (`in-process-agent`: Crafter and the PolicyNet taking turns on one thread, no IPC; a fixed goal where the row has goals); the parts alone (env step, PolicyNet act, each in its own process) are beside it. Both are measured just before and after the producer's runs (mean of the two). Placement: `scheduler` leaves every process to the scheduler; `pinned` runs env-bridge and policy-proc on one CPU and imaginator-proc on another (the task file's `[cpus]`)."
    );
    println!(
        "| goal producer, placement | alone: env step | alone: PolicyNet act p50 / p99 / mean | parts alone 1/(t_env + t_policy), frames/s | in-process agent: env step / PolicyNet per frame | limit: in-process agent, frames/s | first episode, frames/s | steady, frames/s | steady, of the limit | steady, of the parts alone | per frame: env step | render | policy (in the pipeline) | IPC and waiting |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let out_dir = std::env::temp_dir().join(format!("coi-bench-learned-{}", std::process::id()));
    let cpus = coi_runtime::task::allowed_cpus();
    // The acting pair on one CPU, the imaginator on another; the scheduler's choice beside it.
    let mut placements = vec![("scheduler", CpuSpec::default())];
    if let (Some(&first), Some(&last)) = (cpus.first(), cpus.last())
        && first != last
    {
        placements.push(("pinned", CpuSpec::split(last, first)));
    }
    for (i, method) in [Method::Unconditional, Method::TextPrior, Method::Coi]
        .into_iter()
        .enumerate()
    {
        let goal = method != Method::Unconditional;
        let before = Alone::measure(config, bin_dir, &rules, goal)?;
        // Each placement goes first for every other producer: drift favours neither.
        let mut order = placements.clone();
        if i % 2 == 1 {
            order.reverse();
        }
        let mut runs = Vec::new();
        for (name, cpus) in order {
            let mut task_file = learned_task(config, task, method)?;
            task_file.cpus = cpus;
            let deployment = format!("benchl{}-{}-{name}", std::process::id(), method.slug());
            runs.push((
                name,
                run_episodes(task_file, &out_dir, deployment, bin_dir)?,
            ));
        }
        runs.sort_by_key(|(name, _)| *name != "scheduler");
        let alone = before.mean(&Alone::measure(config, bin_dir, &rules, goal)?);
        for (name, episodes) in runs {
            learned_row(&format!("{}, {name}", method.slug()), &alone, &episodes)?;
        }
    }
    let _ = std::fs::remove_dir_all(&out_dir);
    Ok(())
}

/// One row of the learned agent's table: the run's steady rate against the limit.
fn learned_row(label: &str, alone: &Alone, episodes: &[EpisodeResult]) -> anyhow::Result<()> {
    let (first, steady) = episodes
        .split_first()
        .context("the run produced no episode")?;
    let steps: f64 = steady.iter().map(|e| e.steps as f64).sum();
    let seconds: f64 = steady.iter().map(|e| e.env_seconds).sum();
    let fps = steps / seconds.max(1e-9);
    let decide_ms = steady
        .iter()
        .map(|e| e.decide_ms * e.steps as f64)
        .sum::<f64>()
        / steps.max(1.0);
    let period = 1e3 / fps.max(1e-9);
    let share = |ms: f64| format!("{ms:.2} ms ({:.0}%)", 100.0 * ms / period);
    println!(
        "| {label} | {:.3} ms | {:.3} / {:.3} / {:.3} ms | {:.0} | {:.3} / {:.3} ms | {:.0} | {:.0} | {fps:.0} | {:.2} | {:.2} | {} | {} | {} | {} |",
        alone.env,
        alone.policy_p50,
        alone.policy_p99,
        alone.policy,
        alone.parts(),
        alone.agent_env,
        alone.agent_policy,
        alone.agent,
        first.env_fps,
        fps / alone.agent.max(1e-9),
        fps / alone.parts(),
        share(alone.agent_env),
        share(alone.render),
        share(decide_ms),
        share((period - alone.agent_env - decide_ms).max(0.0)),
    );
    Ok(())
}

fn acting_rate(config: BenchConfig, bin_dir: &Path) -> anyhow::Result<()> {
    println!(
        "\n## Acting rate: lockstep, expert policy, delay imaginator every 25 frames, recording on"
    );
    println!(
        "| imagination cost | async frames/s | sync frames/s (Algorithm 2) | async/sync | goals async | goals sync |"
    );
    println!("|---|---|---|---|---|---|");
    let out_dir = std::env::temp_dir().join(format!("coi-bench-{}", std::process::id()));
    for delay_ms in [0u64, 100, 300] {
        let mut row = Vec::new();
        for sync in [false, true] {
            let task = pipeline_task(config.pipeline_steps, delay_ms, sync)?;
            let deployment = format!("bench{}-{delay_ms}-{sync}", std::process::id());
            let ep = one_episode(task, &out_dir, deployment, bin_dir)?;
            // The delay stand-in's goals carry no embedding.
            row.push((ep.env_fps, ep.empty_goals + ep.goals));
        }
        let (a, s) = (row[0], row[1]);
        println!(
            "| {delay_ms} ms | {:.0} | {:.0} | {:.2} | {} | {} |",
            a.0,
            s.0,
            a.0 / s.0.max(1e-9),
            a.1,
            s.1
        );
    }
    let _ = std::fs::remove_dir_all(&out_dir);
    Ok(())
}

/// Runs `task` (one episode) through the runtime and returns what that episode did.
fn one_episode(
    task: TaskFile,
    out_dir: &Path,
    deployment: String,
    bin_dir: &Path,
) -> anyhow::Result<EpisodeResult> {
    run_episodes(task, out_dir, deployment, bin_dir)?
        .into_iter()
        .next()
        .context("the run produced no episode")
}

/// Runs `task` through the runtime and returns what each of its episodes did.
fn run_episodes(
    task: TaskFile,
    out_dir: &Path,
    deployment: String,
    bin_dir: &Path,
) -> anyhow::Result<Vec<EpisodeResult>> {
    let report = session::run(&RunOptions {
        task,
        out_dir: out_dir.to_path_buf(),
        deployment,
        bin_dir: bin_dir.to_path_buf(),
        progress: false,
        run_dir: None,
        frame_counter: None,
        log_episodes: true,
    })?;
    if let Some(failure) = &report.failure {
        anyhow::bail!("benchmark run failed: {failure}");
    }
    Ok(report.episodes)
}

fn pipeline_task(steps: u32, delay_ms: u64, sync: bool) -> anyhow::Result<TaskFile> {
    let sync_line = if sync { "sync_every = 25" } else { "" };
    let text = format!(
        r#"name = "bench"
seed = 4242
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = {steps}
[pacing]
mode = "lockstep"
deadline_ms = 1000
[policy]
kind = "expert"
{sync_line}
[imaginator]
delay_ms = {delay_ms}
every = 25
[[instructions]]
text = "collect stone"
"#
    );
    let task: TaskFile = toml::from_str(&text)?;
    task.check()?;
    Ok(task)
}

/// Which transport a latency measurement uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 zero-copy publish-subscribe, woken by an event in a WaitSet.
    Iceoryx2,
    /// The same bytes copied through a Unix stream socket.
    UnixSocket,
}

fn transport(config: BenchConfig, bin_dir: &Path) -> anyhow::Result<()> {
    println!(
        "\n## Per-frame transport latency, one way, receiver asleep between frames (one frame every 1 ms)"
    );
    println!(
        "| frame | bytes | iceoryx2 p50 µs | iceoryx2 p99 µs | unix socket p50 µs | unix socket p99 µs | socket/iceoryx2 p50 | p99 |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (label, bytes) in [("64×64×3", 64 * 64 * 3), ("640×360×3", 640 * 360 * 3)] {
        let iox = measure(bin_dir, Transport::Iceoryx2, bytes, config.frames)?;
        let uds = measure(bin_dir, Transport::UnixSocket, bytes, config.frames)?;
        println!(
            "| {label} | {bytes} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            iox.0,
            iox.1,
            uds.0,
            uds.1,
            uds.0 / iox.0.max(1e-9),
            uds.1 / iox.1.max(1e-9)
        );
    }
    Ok(())
}

/// Starts a receiver process, sends `count` frames, returns its (p50, p99) in µs.
fn measure(
    bin_dir: &Path,
    transport: Transport,
    bytes: usize,
    count: u64,
) -> anyhow::Result<(f64, f64)> {
    let name = format!("bench{}-{bytes}", std::process::id());
    let socket = std::env::temp_dir().join(format!("coi-bench-{name}.sock"));
    let _ = std::fs::remove_file(&socket);
    let listener = match transport {
        Transport::UnixSocket => {
            Some(UnixListener::bind(&socket).context("binding the bench socket")?)
        }
        Transport::Iceoryx2 => None,
    };
    let kind = match transport {
        Transport::Iceoryx2 => "iceoryx2",
        Transport::UnixSocket => "unix-socket",
    };
    let mut child = Command::new(bin_dir.join("coi"))
        .args(["bench-peer", "--transport", kind, "--deployment", &name])
        .args([
            "--bytes",
            &bytes.to_string(),
            "--count",
            &count.to_string(),
            "--socket",
        ])
        .arg(&socket)
        .stdout(Stdio::piped())
        .spawn()
        .context("starting coi bench-peer")?;
    let mut lines = BufReader::new(child.stdout.take().context("peer stdout")?).lines();
    let mut frame = vec![0u8; bytes];
    match transport {
        Transport::Iceoryx2 => {
            let deployment = Deployment::new(&name)?;
            let _registration = deployment.register()?;
            let node = deployment.node(Role::Probe)?;
            let (publisher, notifier) = open_slice_sender(&node, bytes)?;
            wait_ready(&mut lines)?;
            for i in 0..count {
                let sample = publisher
                    .loan_slice_uninit(bytes)
                    .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
                // The frame is produced in place in shared memory.
                let mut sample = sample.write_from_fn(|j| (i as usize + j) as u8);
                sample.payload_mut()[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
                sample.send().map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
                notifier
                    .notify()
                    .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Transport::UnixSocket => {
            let (mut stream, _) = listener
                .context("listener")?
                .accept()
                .context("accepting the peer")?;
            wait_ready(&mut lines)?;
            for i in 0..count {
                for (j, b) in frame.iter_mut().enumerate() {
                    *b = (i as usize + j) as u8;
                }
                frame[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
                stream.write_all(&frame).context("writing a frame")?;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    let result = lines.next().context("the peer printed no result")??;
    let _ = child.wait();
    let _ = std::fs::remove_file(&socket);
    let v: serde_json::Value =
        serde_json::from_str(&result).context("parsing the peer's result")?;
    Ok((
        v["p50_us"].as_f64().unwrap_or(f64::NAN),
        v["p99_us"].as_f64().unwrap_or(f64::NAN),
    ))
}

fn wait_ready(lines: &mut impl Iterator<Item = std::io::Result<String>>) -> anyhow::Result<()> {
    let line = lines
        .next()
        .context("the peer exited before it was ready")??;
    anyhow::ensure!(line == "ready", "unexpected peer output {line:?}");
    // Let the subscriber connect (iceoryx2) before the first frame.
    std::thread::sleep(Duration::from_millis(100));
    Ok(())
}

type SlicePublisher = coi_protocol::iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>;
type SliceSubscriber = coi_protocol::iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ()>;

fn service_name() -> anyhow::Result<ServiceName> {
    ServiceName::new("coi/bench/transport").map_err(|e| anyhow::anyhow!("{e:?}"))
}

fn open_slice_sender(
    node: &Node<ipc::Service>,
    bytes: usize,
) -> anyhow::Result<(
    SlicePublisher,
    coi_protocol::iceoryx2::port::notifier::Notifier<ipc::Service>,
)> {
    let name = service_name()?;
    let service = node
        .service_builder(&name)
        .publish_subscribe::<[u8]>()
        .subscriber_max_buffer_size(2)
        .max_publishers(1)
        .max_subscribers(1)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(bytes)
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let event = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok((publisher, notifier))
}

/// The receiving side (`coi bench-peer`): prints `ready`, receives `count` frames, prints
/// `{"p50_us":…, "p99_us":…}`.
pub fn peer(
    transport: Transport,
    deployment: &str,
    bytes: usize,
    count: u64,
    socket: &PathBuf,
) -> anyhow::Result<()> {
    let mut latencies = Vec::with_capacity(count as usize);
    let mut stdout = std::io::stdout();
    match transport {
        Transport::Iceoryx2 => {
            let deployment = Deployment::new(deployment)?;
            let node = deployment.node(Role::Probe)?;
            let name = service_name()?;
            let service = node
                .service_builder(&name)
                .publish_subscribe::<[u8]>()
                .subscriber_max_buffer_size(2)
                .max_publishers(1)
                .max_subscribers(1)
                .open_or_create()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let subscriber: SliceSubscriber = service
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let event = node
                .service_builder(&name)
                .event()
                .open_or_create()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let listener = event
                .listener_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let waitset = WaitSetBuilder::new()
                .create::<ipc::Service>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let _guard = waitset
                .attach_notification(&listener)
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            writeln!(stdout, "ready")?;
            stdout.flush()?;
            let deadline = Instant::now() + Duration::from_secs(60);
            while (latencies.len() as u64) < count && Instant::now() < deadline {
                let r = waitset
                    .wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        Duration::from_secs(1),
                    )
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?;
                if matches!(
                    r,
                    WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
                ) {
                    break;
                }
                listener
                    .try_wait(|_| {})
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?;
                while let Some(sample) =
                    subscriber.receive().map_err(|e| anyhow::anyhow!("{e:?}"))?
                {
                    let now = monotonic_ns();
                    let data: &[u8] = sample.payload();
                    let sent = u64::from_le_bytes(data[..8].try_into()?);
                    std::hint::black_box(data[data.len() - 1]);
                    latencies.push(now.saturating_sub(sent));
                }
            }
        }
        Transport::UnixSocket => {
            let mut stream = UnixStream::connect(socket).context("connecting the bench socket")?;
            writeln!(stdout, "ready")?;
            stdout.flush()?;
            let mut frame = vec![0u8; bytes];
            for _ in 0..count {
                stream.read_exact(&mut frame).context("reading a frame")?;
                let now = monotonic_ns();
                let sent = u64::from_le_bytes(frame[..8].try_into()?);
                std::hint::black_box(frame[bytes - 1]);
                latencies.push(now.saturating_sub(sent));
            }
        }
    }
    latencies.sort_unstable();
    let pct = |p: f64| {
        latencies
            .get(((latencies.len() as f64 - 1.0) * p).round() as usize)
            .map_or(f64::NAN, |ns| *ns as f64 / 1000.0)
    };
    writeln!(
        stdout,
        "{}",
        serde_json::json!({"n": latencies.len(), "p50_us": pct(0.5), "p99_us": pct(0.99)})
    )?;
    Ok(())
}
