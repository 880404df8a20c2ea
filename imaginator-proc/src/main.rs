//! imaginator-proc binary: build the producer plugin and the ports, then run.

use std::time::Duration;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use coi_imaginator::delay::Delay;
use coi_imaginator::proc::{ImaginatorPorts, Schedule};
use coi_protocol::Deployment;

/// Which goal producer runs.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum Kind {
    /// Stand-in for tests and benchmarks: burn CPU for --delay-ms, then echo the frame.
    Delay,
}

/// Produces goals for a coi deployment (`COI_DEPLOYMENT` names it).
#[derive(Debug, Parser)]
struct Args {
    /// Goal producer plugin.
    #[arg(long, value_enum, default_value = "delay")]
    producer: Kind,
    /// Delay: CPU time burnt per imagination, milliseconds.
    #[arg(long, default_value_t = 100)]
    delay_ms: u64,
    /// Imagine at most every k frames.
    #[arg(long, default_value_t = 25)]
    every: u64,
    /// Imagine back to back instead of every k frames.
    #[arg(long)]
    continuous: bool,
}

fn main() -> std::process::ExitCode {
    coi_protocol::iceoryx2::prelude::set_log_level_from_env_or(
        coi_protocol::iceoryx2::prelude::LogLevel::Error,
    );
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("imaginator-proc: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut producer = match args.producer {
        Kind::Delay => Delay::new(Duration::from_millis(args.delay_ms)),
    };
    let schedule = if args.continuous {
        Schedule::Continuous
    } else {
        Schedule::Every(args.every.max(1))
    };
    let deployment = Deployment::from_env().context("opening the deployment")?;
    let ports = ImaginatorPorts::open(&deployment).context("opening the imaginator's ports")?;
    let produced =
        coi_imaginator::proc::run(&ports, &mut producer, schedule).context("imagining")?;
    eprintln!("imaginator-proc: {produced} goals published");
    Ok(())
}
