//! policy-proc binary: build the policy plugin and the ports, then run.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use coi_models::WeightsError;
use coi_policy::Policy;
use coi_policy::policies::{Expert, ExpertConfig, Learned, LearnedConfig, Perturbed, RandomPolicy};
use coi_policy::proc::{PolicyConfig, PolicyPorts};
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
    #[arg(long, default_value_t = coi_policy::policies::learned::DEFAULT_GUIDANCE)]
    guidance: f64,
    /// PolicyNet: take the most likely action instead of sampling.
    #[arg(long)]
    greedy: bool,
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
