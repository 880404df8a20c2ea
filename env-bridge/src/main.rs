//! env-bridge binary: parse the configuration, open Crafter and the ports, run.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use coi_env_bridge::{BridgePorts, Crafter, CrafterError};
use coi_protocol::PythonEnv;
use coi_protocol::config::EnvBridgeConfig;
use coi_protocol::{Deployment, exit};

/// Real Crafter behind iceoryx2 (started by `coi`; `COI_DEPLOYMENT` names the deployment).
#[derive(Debug, Parser)]
struct Args {
    /// The whole configuration as JSON: the fields of `coi_protocol::config::EnvBridgeConfig`
    /// (what `coi` hands over; a missing field keeps its default).
    #[arg(long, default_value = "{}")]
    config: String,
    /// Benchmark only: step Crafter N times in-process (no IPC, no recording), print steps/s
    /// as JSON and exit.
    #[arg(long)]
    bench_steps: Option<u64>,
}

fn main() -> ExitCode {
    exit::init_logging();
    exit::exit_code("env-bridge", run(), |e: &anyhow::Error| {
        e.chain()
            .any(|c| matches!(c.downcast_ref(), Some(CrafterError::Missing { .. })))
    })
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let config: EnvBridgeConfig = serde_json::from_str(&args.config).context("parsing --config")?;
    let python = PythonEnv::locate().map_err(|detail| CrafterError::Missing { detail })?;
    if let Some(steps) = args.bench_steps {
        let crafter = Crafter::open_with(&python, &config.rules, config.render)
            .context("starting Crafter")?;
        return bench_steps(&crafter, config.seed, steps);
    }
    let deployment = Deployment::from_env().context("opening the deployment")?;
    let ports = BridgePorts::open(&deployment, &config).context("opening the bridge's ports")?;
    // A cold start (interpreter, crafter, numba) takes seconds: the imports run beside this
    // thread, which keeps saying "starting". The interpreter is this thread's (Python's main
    // thread), initialised first.
    let started = Instant::now();
    pyo3::Python::initialize();
    let crafter = ports
        .heartbeat()
        .while_starting("importing Crafter", || {
            Crafter::open_with(&python, &config.rules, config.render)
        })
        .context("reporting the start")?
        .context("starting Crafter")?;
    eprintln!(
        "env-bridge: Crafter started in {} ms",
        started.elapsed().as_millis()
    );
    let summary = coi_env_bridge::run(&ports, &crafter, &config).context("running episodes")?;
    eprintln!(
        "env-bridge: {} episodes, {} frames, {} missed actions, {} missed ticks, {} guarded moves{}",
        summary.episodes,
        summary.frames,
        summary.misses,
        summary.missed_ticks,
        summary.guarded,
        if summary.interrupted {
            " (stopped by signal)"
        } else {
            ""
        }
    );
    Ok(())
}

/// Raw Crafter speed in this process: render + state extraction, the bridge's per-step work
/// without shared memory (the resets between episodes apart). Actions cycle through the four moves and `do`, the mix a task-following
/// policy mostly sends (sleeping renders a darkened, noisier view and would skew the figure).
fn bench_steps(crafter: &Crafter, seed: u64, steps: u64) -> anyhow::Result<()> {
    use coi_protocol::payload::{FRAME_BYTES, WorldState};
    let mut pixels = Box::new([0u8; FRAME_BYTES]);
    // SAFETY: WorldState is plain old data.
    let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
    crafter.reset(seed, &mut pixels, &mut state)?;
    let start = Instant::now();
    let rendered_before = crafter.render_time();
    let mut resets = 0;
    // A reset generates a new world, far slower than a step: kept out of the step figures.
    let (mut reset_time, mut reset_render) = (Duration::ZERO, Duration::ZERO);
    for i in 0..steps {
        let action = [1, 3, 2, 4, 5][(i % 5) as usize];
        if crafter.step(action, &mut pixels, &mut state)?.done {
            let (began, rendered) = (Instant::now(), crafter.render_time());
            crafter.reset(seed + i, &mut pixels, &mut state)?;
            reset_time += began.elapsed();
            reset_render += crafter.render_time() - rendered;
            resets += 1;
        }
    }
    let secs = (start.elapsed() - reset_time).as_secs_f64();
    let render_s = (crafter.render_time() - rendered_before - reset_render).as_secs_f64();
    println!(
        "{}",
        serde_json::json!({"steps": steps, "resets": resets, "seconds": secs,
            "reset_seconds": reset_time.as_secs_f64(),
            "steps_per_s": steps as f64 / secs, "rust_render_s": render_s})
    );
    Ok(())
}
