//! `coi`: the one command of a coi deployment.

mod bench;
mod expert_table;
mod results;
mod schedule;
mod session;
mod supervisor;
mod task;

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

/// Chain-of-Imagination agents as separate processes over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a task file: start env-bridge, policy-proc and imaginator-proc, publish the
    /// instruction schedule, supervise, write results.
    Run {
        /// The task file (TOML).
        task: PathBuf,
        /// Parent folder of the run folder.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// iceoryx2 deployment name (default: unique per run).
        #[arg(long)]
        deployment: Option<String>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Throughput and latency figures on this machine (prints, asserts nothing).
    Bench {
        /// Raw Crafter steps.
        #[arg(long, default_value_t = 3000)]
        raw_steps: u64,
        /// Steps per pipeline episode.
        #[arg(long, default_value_t = 1000)]
        pipeline_steps: u32,
        /// Frames per transport measurement.
        #[arg(long, default_value_t = 2000)]
        frames: u64,
    },
    /// The scripted expert's success table through the real runtime (instruction × seed).
    ExpertTable {
        /// Seeds (one episode each).
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// First seed.
        #[arg(long, default_value_t = 1000)]
        first_seed: u64,
        /// Steps per episode.
        #[arg(long, default_value_t = 300)]
        steps: u32,
    },
    /// The receiving side of a transport measurement (started by `coi bench`).
    #[command(hide = true)]
    BenchPeer {
        #[arg(long, value_enum)]
        transport: bench::Transport,
        #[arg(long)]
        deployment: String,
        #[arg(long)]
        bytes: usize,
        #[arg(long)]
        count: u64,
        #[arg(long)]
        socket: PathBuf,
    },
    /// Publish one instruction into a running deployment.
    Instruct {
        /// Deployment name.
        #[arg(long)]
        deployment: String,
        /// Instruction id (must increase over the run).
        #[arg(long, default_value_t = 1_000_000)]
        id: u32,
        /// The text (1..=256 bytes of UTF-8).
        text: OsString,
    },
}

fn main() -> ExitCode {
    coi_protocol::iceoryx2::prelude::set_log_level_from_env_or(
        coi_protocol::iceoryx2::prelude::LogLevel::Error,
    );
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("coi: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn bin_dir() -> anyhow::Result<PathBuf> {
    std::env::current_exe()
        .context("locating the coi binary")?
        .parent()
        .map(PathBuf::from)
        .context("the coi binary has no folder")
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Bench {
            raw_steps,
            pipeline_steps,
            frames,
        } => {
            let config = bench::BenchConfig {
                raw_steps,
                pipeline_steps,
                frames,
            };
            bench::bench(config, &bin_dir()?)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::ExpertTable {
            seeds,
            first_seed,
            steps,
        } => {
            expert_table::expert_table(seeds, first_seed, steps, &bin_dir()?)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchPeer {
            transport,
            deployment,
            bytes,
            count,
            socket,
        } => {
            bench::peer(transport, &deployment, bytes, count, &socket)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Run {
            task,
            out,
            deployment,
            quiet,
        } => {
            let task = task::TaskFile::load(&task)?;
            let bin_dir = bin_dir()?;
            let deployment = deployment.unwrap_or_else(|| format!("run{}", std::process::id()));
            let report = session::run(&session::RunOptions {
                task,
                out_dir: out,
                deployment,
                bin_dir,
                progress: !quiet,
            })?;
            eprintln!(
                "coi: {} episodes in {:.1} s ({:.0} frames/s); results in {}",
                report.episodes.len(),
                report.wall_s,
                report.frames_per_s,
                report.run_dir.join("results").display()
            );
            if !report.leftover_files.is_empty() {
                eprintln!(
                    "coi: warning: shared memory left behind: {:?}",
                    report.leftover_files
                );
            }
            if let Some(failure) = report.failure {
                eprintln!("coi: run failed: {failure}");
                return Ok(ExitCode::FAILURE);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Instruct {
            deployment,
            id,
            text,
        } => {
            use std::os::unix::ffi::OsStrExt;
            let bytes = text.as_bytes();
            coi_protocol::payload::Instruction::validate(bytes)
                .context("refusing the instruction")?;
            let deployment = coi_protocol::Deployment::new(&deployment)?;
            let node = deployment.node(coi_protocol::Role::Probe)?;
            let sender = deployment.sender::<coi_protocol::payload::Instruction>(&node)?;
            let mut sample = sender.loan()?;
            sample
                .payload_mut()
                .fill(id, bytes, coi_protocol::clock::monotonic_ns())
                .context("refusing the instruction")?;
            sender.send(sample)?;
            // Receivers map a publisher's memory when they next receive; stay until they have.
            std::thread::sleep(std::time::Duration::from_millis(500));
            Ok(ExitCode::SUCCESS)
        }
    }
}
