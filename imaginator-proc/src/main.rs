//! imaginator-proc binary: build the producer plugin and the ports, then run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use coi_imaginator::Producer;
use coi_imaginator::baselines::{MemoryProducer, Noise, OracleProducer, TextPriorProducer};
use coi_imaginator::coi::{CoiProducer, card_decoding, chosen_goal_path};
use coi_imaginator::delay::Delay;
use coi_imaginator::latent_diffusion::{LatentDiffusionProducer, card_sampling};
use coi_imaginator::proc::{ImaginatorPorts, Schedule};
use coi_models::{Decoding, Sampling, TextEncoder, WeightsError};
use coi_protocol::config::GoalPath;
use coi_protocol::payload::GoalProducer;
use coi_protocol::{Deployment, exit};

/// Produces goals for a coi deployment (`COI_DEPLOYMENT` names it).
#[derive(Debug, Parser)]
struct Args {
    /// Goal producer plugin: coi, latent-diffusion, text-prior, memory, noise, oracle, or
    /// delay (the stand-in for tests and benchmarks).
    #[arg(long, default_value = "delay")]
    producer: GoalProducer,
    /// Delay: CPU time burnt per imagination, milliseconds.
    #[arg(long, default_value_t = 100)]
    delay_ms: u64,
    /// Imagine at most every k frames.
    #[arg(long, default_value_t = 25)]
    every: u64,
    /// Imagine back to back instead of every k frames.
    #[arg(long)]
    continuous: bool,
    /// Folder of the learned weights (policy_net, text_prior, memory).
    #[arg(long, default_value = "models/weights")]
    weights_dir: PathBuf,
    /// Folder of all-MiniLM-L6-v2 (default: from the project venv).
    #[arg(long)]
    minilm: Option<PathBuf>,
    /// Seed of the noise producer and of latent-diffusion's starting noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// coi: unmasking rounds; latent-diffusion: DDIM steps (default: the card's `decoding` /
    /// `sampling`, chosen on validation).
    #[arg(long)]
    imagine_steps: Option<usize>,
    /// coi, latent-diffusion: classifier-free guidance on the instruction.
    #[arg(long)]
    text_scale: Option<f32>,
    /// coi, latent-diffusion: classifier-free guidance on the current frame.
    #[arg(long)]
    image_scale: Option<f32>,
    /// Threads of candle's CPU kernels (the PolicyNet, the Imaginator).
    #[arg(long, default_value_t = coi_models::DEFAULT_THREADS)]
    threads: usize,
    /// coi: least probability of a changed inventory count for the imagination to change it.
    #[arg(long)]
    change_threshold: Option<f32>,
    /// coi: how an imagination becomes the goal (default: what `goal_generator.json` chose on
    /// the validation split; identity where the weights folder has no Goal Generator).
    #[arg(long)]
    goal_generator: Option<GoalPath>,
}

/// The card's decoding with any flag given on the command line.
fn decoding(args: &Args) -> anyhow::Result<Decoding> {
    let card = card_decoding(&args.weights_dir.join("imaginator.json"))?;
    Ok(Decoding {
        steps: args.imagine_steps.unwrap_or(card.steps),
        text_scale: args.text_scale.unwrap_or(card.text_scale),
        image_scale: args.image_scale.unwrap_or(card.image_scale),
        change_threshold: args.change_threshold.or(card.change_threshold),
    })
}

/// latent-diffusion: the card's sampling with any flag given on the command line.
fn sampling(args: &Args) -> anyhow::Result<Sampling> {
    let card = card_sampling(&args.weights_dir.join("latent_diffusion.json"))?;
    Ok(Sampling {
        steps: args.imagine_steps.unwrap_or(card.steps),
        text_scale: args.text_scale.unwrap_or(card.text_scale),
        image_scale: args.image_scale.unwrap_or(card.image_scale),
    })
}

fn main() -> ExitCode {
    exit::init_logging();
    // Bad weights: refuse to start, and say it is not worth a restart.
    exit::exit_code("imaginator-proc", run(), |e: &anyhow::Error| {
        e.chain()
            .any(|c| c.downcast_ref::<WeightsError>().is_some())
    })
}

fn minilm_dir(args: &Args) -> anyhow::Result<PathBuf> {
    match &args.minilm {
        Some(dir) => Ok(dir.clone()),
        None => TextEncoder::default_dir().context(
            "all-MiniLM-L6-v2 not found in the project venv (./setup.sh), or pass --minilm",
        ),
    }
}

fn noise_std(card: &Path) -> anyhow::Result<(usize, f32)> {
    let text = std::fs::read(card).with_context(|| format!("reading {}", card.display()))?;
    let v: serde_json::Value =
        serde_json::from_slice(&text).with_context(|| format!("parsing {}", card.display()))?;
    let dim = v["config"]["goal_dim"]
        .as_u64()
        .with_context(|| format!("{}: no config.goal_dim", card.display()))?;
    let std = v["goal_embedding_std"]
        .as_f64()
        .with_context(|| format!("{}: no goal_embedding_std", card.display()))?;
    Ok((dim as usize, std as f32))
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    // SAFETY: nothing but this thread runs yet.
    unsafe { coi_models::set_cpu_threads(args.threads) };
    let deployment = Deployment::from_env().context("opening the deployment")?;
    let ports = ImaginatorPorts::open(&deployment).context("opening the imaginator's ports")?;
    ports
        .heartbeat()
        .starting("loading the goal producer")
        .context("reporting the start")?;
    let w = &args.weights_dir;
    let policy_net = w.join("policy_net.safetensors");
    let mut producer: Box<dyn Producer> = match args.producer {
        GoalProducer::Delay => Box::new(Delay::new(Duration::from_millis(args.delay_ms))),
        GoalProducer::Noise => {
            let (dim, std) = noise_std(&policy_net.with_extension("json"))?;
            Box::new(Noise::new(dim, std, args.seed))
        }
        GoalProducer::TextPrior => Box::new(TextPriorProducer::open(
            &minilm_dir(&args)?,
            &w.join("text_prior.safetensors"),
        )?),
        GoalProducer::Memory => Box::new(MemoryProducer::open(
            &minilm_dir(&args)?,
            &policy_net,
            &w.join("memory.safetensors"),
        )?),
        GoalProducer::Oracle => {
            let frames = ports
                .extra_receiver(&deployment, 2)
                .context("opening the oracle's service")?;
            Box::new(OracleProducer::open(&policy_net, frames)?)
        }
        GoalProducer::Imaginator => Box::new(CoiProducer::open(
            &minilm_dir(&args)?,
            w,
            Some(decoding(&args)?),
            args.every,
            match args.goal_generator {
                Some(path) => path,
                None => chosen_goal_path(w)?,
            },
        )?),
        GoalProducer::LatentDiffusion => Box::new(LatentDiffusionProducer::open(
            &minilm_dir(&args)?,
            w,
            Some(sampling(&args)?),
            args.every,
            args.seed,
        )?),
    };
    let schedule = if args.continuous {
        Schedule::Continuous
    } else {
        Schedule::Every(args.every.max(1))
    };
    let produced =
        coi_imaginator::proc::run(&ports, producer.as_mut(), schedule).context("imagining")?;
    eprintln!("imaginator-proc: {produced} goals published");
    Ok(())
}
