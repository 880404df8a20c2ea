//! policy-proc binary: build the policy plugin and the ports, then run.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use coi_expert::{Expert, ExpertConfig};
use coi_models::WeightsError;
use coi_policy::policies::{Learned, Perturbed, RandomPolicy};
use coi_policy::proc::{PolicyConfig, PolicyPorts};
use coi_policy::{Observation, Policy};
use coi_protocol::config::{PolicyPlugin, PolicyProcConfig};
use coi_protocol::{Deployment, exit};

/// Acts on every frame of a coi deployment (`COI_DEPLOYMENT` names it).
#[derive(Debug, Parser)]
struct Args {
    /// The whole configuration as JSON: the fields of `coi_protocol::config::PolicyProcConfig`
    /// (what `coi` hands over; a missing field keeps its default).
    #[arg(long, default_value = "{}")]
    config: String,
    /// Benchmark only: time the PolicyNet's `act` on N frames in this process (no IPC),
    /// print p50/p99/mean as JSON and exit (the config's plugin must be `policy-net`).
    #[arg(long)]
    bench_frames: Option<usize>,
}

fn main() -> ExitCode {
    exit::init_logging();
    // Bad weights: refuse to start rather than act on garbage, and say a restart won't help.
    exit::exit_code("policy-proc", run(), |e: &anyhow::Error| {
        e.chain()
            .any(|c| c.downcast_ref::<WeightsError>().is_some())
    })
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let config: PolicyProcConfig =
        serde_json::from_str(&args.config).context("parsing --config")?;
    // SAFETY: nothing but this thread runs yet.
    unsafe { coi_models::set_cpu_threads(config.threads) };
    if let Some(frames) = args.bench_frames {
        return bench_frames(&config, frames);
    }
    let deployment = Deployment::from_env().context("opening the deployment")?;
    let ports = PolicyPorts::open(&deployment).context("opening the policy's ports")?;
    ports
        .heartbeat()
        .starting("loading the policy")
        .context("reporting the start")?;
    let mut policy: Box<dyn Policy> = match &config.policy {
        PolicyPlugin::Expert { survival } => Box::new(Expert::new(ExpertConfig {
            survival: *survival,
        })),
        PolicyPlugin::Random {} => Box::new(RandomPolicy::new(config.seed)),
        PolicyPlugin::PolicyNet { .. } => Box::new(learned(&config)?),
    };
    if config.perturb > 0.0 {
        policy = Box::new(Perturbed::new(policy, config.perturb, config.seed));
    }
    let waits = PolicyConfig {
        sync_every: config.sync_every,
        sync_timeout: Duration::from_millis(config.sync_timeout_ms),
    };
    let summary = coi_policy::proc::run(&ports, policy.as_mut(), waits).context("acting")?;
    eprintln!(
        "policy-proc: {} actions, {} frames skipped without world state",
        summary.actions, summary.skipped
    );
    Ok(())
}

/// The PolicyNet plugin the config names.
fn learned(config: &PolicyProcConfig) -> anyhow::Result<Learned> {
    Learned::from_config(config)
        .context("refusing to start")?
        .context("the config's policy is not the PolicyNet")
}

/// The PolicyNet's time per frame in this process (the plugin's `act`: frame and goal to
/// tensors, one pass, sampling), on a fixed frame and goal; prints the figures as JSON.
fn bench_frames(config: &PolicyProcConfig, frames: usize) -> anyhow::Result<()> {
    use coi_protocol::payload::Frame;
    let mut policy = learned(config)?;
    // SAFETY: Frame is plain old data: all-zero bytes are valid.
    let mut frame: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for p in frame.pixels.iter_mut() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        *p = x as u8;
    }
    let goal = policy.bench_goal();
    let obs = Observation {
        frame: &frame,
        world: None,
        goal: Some(&*goal),
        instruction: None,
    };
    let mut ms = Vec::with_capacity(frames);
    for i in 0..frames + 50 {
        let t = std::time::Instant::now();
        std::hint::black_box(policy.act(&obs)?);
        if i >= 50 {
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len().max(1) as f64;
    println!(
        "{}",
        serde_json::json!({
            "frames": frames,
            "p50_ms": ms[ms.len() / 2],
            "p99_ms": ms[ms.len() * 99 / 100],
            "mean_ms": mean,
        })
    );
    Ok(())
}
