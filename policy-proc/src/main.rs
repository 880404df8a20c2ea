//! policy-proc binary: build the policy plugin and the ports, then run.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use coi_expert::{Expert, ExpertConfig};
use coi_models::WeightsError;
use coi_policy::policies::{Learned, LearnedConfig, Perturbed, RandomPolicy};
use coi_policy::proc::{PolicyConfig, PolicyPorts};
use coi_policy::{Observation, Policy};
use coi_protocol::{Deployment, exit};

/// Which policy plugin acts.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum Kind {
    /// Scripted expert on the privileged world state.
    Expert,
    /// Uniformly random actions.
    Random,
    /// The learned PolicyNet on frame + newest goal embedding (candle).
    PolicyNet,
}

/// Acts on every frame of a coi deployment (`COI_DEPLOYMENT` names it).
#[derive(Debug, Parser)]
struct Args {
    /// Policy plugin.
    #[arg(long, value_enum, default_value = "expert")]
    policy: Kind,
    /// Expert: fight, drink, eat and sleep when needed.
    #[arg(long)]
    survival: bool,
    /// Random: seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Share of steps (0..1) replaced by bursts of random actions, recorded as perturbed.
    #[arg(long, default_value_t = 0.0)]
    perturb: f64,
    /// Synchronous baseline: every k frames wait for the goal imagined from that frame.
    #[arg(long)]
    sync_every: Option<u64>,
    /// Longest synchronous wait in milliseconds.
    #[arg(long, default_value_t = 5000)]
    sync_timeout_ms: u64,
    /// PolicyNet: the weights (`.safetensors` with its `.json` card beside it).
    #[arg(long, default_value = "models/weights/policy_net.safetensors")]
    weights: PathBuf,
    /// PolicyNet: classifier-free guidance scale (1: the plain conditional policy).
    #[arg(long, default_value_t = coi_protocol::config::DEFAULT_GUIDANCE)]
    guidance: f64,
    /// PolicyNet: take the most likely action instead of sampling.
    #[arg(long)]
    greedy: bool,
    /// Threads of candle's CPU kernels (the PolicyNet, the Imaginator).
    #[arg(long, default_value_t = coi_models::DEFAULT_THREADS)]
    threads: usize,
    /// Benchmark only: time the PolicyNet's `act` on N frames in this process (no IPC),
    /// print p50/p99/mean as JSON and exit.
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
    // SAFETY: nothing but this thread runs yet.
    unsafe { coi_models::set_cpu_threads(args.threads) };
    if let Some(frames) = args.bench_frames {
        return bench_frames(&args, frames);
    }
    let deployment = Deployment::from_env().context("opening the deployment")?;
    let ports = PolicyPorts::open(&deployment).context("opening the policy's ports")?;
    ports
        .heartbeat()
        .starting("loading the policy")
        .context("reporting the start")?;
    let mut policy: Box<dyn Policy> = match args.policy {
        Kind::Expert => Box::new(Expert::new(ExpertConfig {
            survival: args.survival,
        })),
        Kind::Random => Box::new(RandomPolicy::new(args.seed)),
        Kind::PolicyNet => {
            let cfg = LearnedConfig {
                guidance: args.guidance,
                greedy: args.greedy,
                seed: args.seed,
            };
            Box::new(Learned::open(&args.weights, cfg).context("refusing to start")?)
        }
    };
    if args.perturb > 0.0 {
        policy = Box::new(Perturbed::new(policy, args.perturb, args.seed));
    }
    let config = PolicyConfig {
        sync_every: args.sync_every,
        sync_timeout: Duration::from_millis(args.sync_timeout_ms),
    };
    let summary = coi_policy::proc::run(&ports, policy.as_mut(), config).context("acting")?;
    eprintln!(
        "policy-proc: {} actions, {} frames skipped without world state",
        summary.actions, summary.skipped
    );
    Ok(())
}

/// The PolicyNet's time per frame in this process (the plugin's `act`: frame and goal to
/// tensors, one pass, sampling), on a fixed frame and goal; prints the figures as JSON.
fn bench_frames(args: &Args, frames: usize) -> anyhow::Result<()> {
    use coi_protocol::payload::{Frame, GOAL_MAX_DIM, Goal};
    let cfg = LearnedConfig {
        guidance: args.guidance,
        greedy: args.greedy,
        seed: args.seed,
    };
    let mut policy = Learned::open(&args.weights, cfg).context("refusing to start")?;
    // SAFETY: Frame and Goal are plain old data: all-zero bytes are valid.
    let (mut frame, mut goal): (Box<Frame>, Box<Goal>) =
        unsafe { (Box::new(std::mem::zeroed()), Box::new(std::mem::zeroed())) };
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for p in frame.pixels.iter_mut() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        *p = x as u8;
    }
    goal.dim = policy.goal_dim() as u32;
    for (i, v) in goal.embedding.iter_mut().take(GOAL_MAX_DIM).enumerate() {
        *v = ((i * 37 % 101) as f32 - 50.0) / 50.0;
    }
    let obs = Observation {
        frame: &frame,
        world: None,
        goal: Some(&goal),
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
