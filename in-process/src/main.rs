//! in-process-agent: the learned agent with no processes between its parts. One thread steps
//! Crafter (env-bridge's own `Crafter`, Rust render) and acts on each frame with the PolicyNet
//! (policy-proc's own plugin), in turn, as a single-process agent would. Its rate is the limit
//! that `coi bench` holds the multi-process pipeline against: the same work per frame, with the
//! caches each part leaves to the other, and no IPC.

use anyhow::Context;
use clap::Parser;
use coi_env_bridge::Crafter;
use coi_policy::policies::Learned;
use coi_policy::{Observation, Policy};
use coi_protocol::PythonEnv;
use coi_protocol::config::{EnvBridgeConfig, PolicyProcConfig};
use coi_protocol::payload::{Frame, WorldState};
use std::time::{Duration, Instant};

/// Steps Crafter and acts with the PolicyNet in one process; prints the figures as JSON.
#[derive(Debug, Parser)]
struct Args {
    /// env-bridge's configuration as JSON (`coi_protocol::config::EnvBridgeConfig`: rules,
    /// render, seed).
    #[arg(long, default_value = "{}")]
    env: String,
    /// policy-proc's configuration as JSON (`coi_protocol::config::PolicyProcConfig`; its
    /// plugin must be `policy-net`).
    #[arg(long, default_value = "{}")]
    policy: String,
    /// Frames acted on and stepped (after 50 that warm up).
    #[arg(long, default_value_t = 3000)]
    steps: u64,
    /// Act toward a fixed goal (the PolicyNet's work is the same whatever the goal says);
    /// without it, unconditionally.
    #[arg(long)]
    goal: bool,
}

const WARM_UP: u64 = 50;

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let env: EnvBridgeConfig = serde_json::from_str(&args.env).context("parsing --env")?;
    let policy_config: PolicyProcConfig =
        serde_json::from_str(&args.policy).context("parsing --policy")?;
    // SAFETY: nothing but this thread runs yet.
    unsafe { coi_models::set_cpu_threads(policy_config.threads) };
    let mut policy = Learned::from_config(&policy_config)
        .context("loading the PolicyNet")?
        .context("the policy config does not name the PolicyNet")?;
    let python = PythonEnv::locate()
        .map_err(|detail| anyhow::anyhow!("{detail}"))
        .context("finding the project's Python")?;
    pyo3::Python::initialize();
    let crafter =
        Crafter::open_with(&python, &env.rules, env.render).context("starting Crafter")?;

    // SAFETY: Frame and WorldState are plain old data: all-zero bytes are valid.
    let (mut frame, mut state): (Box<Frame>, Box<WorldState>) =
        unsafe { (Box::new(std::mem::zeroed()), Box::new(std::mem::zeroed())) };
    let fixed = policy.bench_goal();
    let goal = args.goal.then_some(&*fixed);
    let mut seed = env.seed;
    crafter
        .reset(seed, &mut frame.pixels, &mut state)
        .context("resetting Crafter")?;
    policy.begin_episode(0);

    let (mut env_time, mut policy_time, mut between) =
        (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let mut start = Instant::now();
    let mut resets = 0u64;
    for i in 0..WARM_UP + args.steps {
        if i == WARM_UP {
            (env_time, policy_time, between) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
            resets = 0;
            start = Instant::now();
        }
        let t = Instant::now();
        let obs = Observation {
            frame: &frame,
            world: None,
            goal,
            instruction: None,
        };
        let action = policy.act(&obs).context("acting")?.action;
        let acted = Instant::now();
        policy_time += acted - t;
        let done = crafter
            .step(action, &mut frame.pixels, &mut state)
            .context("stepping Crafter")?
            .done;
        env_time += acted.elapsed();
        if done {
            // A new world is generated between episodes, outside the frames measured (as
            // the pipeline's episode rates leave it out).
            let t = Instant::now();
            seed += 1;
            resets += 1;
            crafter
                .reset(seed, &mut frame.pixels, &mut state)
                .context("resetting Crafter")?;
            policy.begin_episode(resets);
            between += t.elapsed();
        }
    }
    let seconds = (start.elapsed() - between).as_secs_f64();
    let steps = args.steps as f64;
    println!(
        "{}",
        serde_json::json!({
            "steps": args.steps,
            "resets": resets,
            "seconds": seconds,
            "frames_per_s": steps / seconds,
            "env_ms": 1e3 * env_time.as_secs_f64() / steps,
            "policy_ms": 1e3 * policy_time.as_secs_f64() / steps,
        })
    );
    Ok(())
}
