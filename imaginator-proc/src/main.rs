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
use coi_protocol::config::ImaginatorProcConfig;
use coi_protocol::payload::GoalProducer;
use coi_protocol::{Deployment, exit};

/// Produces goals for a coi deployment (`COI_DEPLOYMENT` names it).
#[derive(Debug, Parser)]
struct Args {
    /// The whole configuration as JSON: the fields of
    /// `coi_protocol::config::ImaginatorProcConfig` (what `coi` hands over; a missing field keeps
    /// its default).
    #[arg(long, default_value = "{}")]
    config: String,
}

/// The card's decoding with any override the config gives.
fn decoding(config: &ImaginatorProcConfig) -> anyhow::Result<Decoding> {
    let card = card_decoding(&config.weights_dir.join("imaginator.json"))?;
    Ok(Decoding {
        steps: config.imagine_steps.unwrap_or(card.steps),
        text_scale: config.text_scale.unwrap_or(card.text_scale),
        image_scale: config.image_scale.unwrap_or(card.image_scale),
        change_threshold: config.change_threshold.or(card.change_threshold),
    })
}

/// latent-diffusion: the card's sampling with any override the config gives.
fn sampling(config: &ImaginatorProcConfig) -> anyhow::Result<Sampling> {
    let card = card_sampling(&config.weights_dir.join("latent_diffusion.json"))?;
    Ok(Sampling {
        steps: config.imagine_steps.unwrap_or(card.steps),
        text_scale: config.text_scale.unwrap_or(card.text_scale),
        image_scale: config.image_scale.unwrap_or(card.image_scale),
    })
}

fn main() -> ExitCode {
    exit::init_logging();
    // Bad weights: refuse to start, and say it is not worth a restart.
    exit::exit_code("imaginator-proc", run(), |e: &anyhow::Error| {
        e.chain().any(|c| {
            c.downcast_ref::<WeightsError>().is_some() || c.downcast_ref::<NotHere>().is_some()
        })
    })
}

/// A producer this program does not run (a restart won't change that).
#[derive(Debug, thiserror::Error)]
#[error("the {0} producer runs in `python -m coi_plugins.worker`, not in imaginator-proc")]
struct NotHere(&'static str);

fn minilm_dir(config: &ImaginatorProcConfig) -> anyhow::Result<PathBuf> {
    match &config.minilm {
        Some(dir) => Ok(dir.clone()),
        None => TextEncoder::default_dir().context(
            "all-MiniLM-L6-v2 not found in the project venv (./setup.sh), or set `minilm`",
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
    let config: ImaginatorProcConfig =
        serde_json::from_str(&args.config).context("parsing --config")?;
    // SAFETY: nothing but this thread runs yet.
    unsafe { coi_models::set_cpu_threads(config.threads) };
    let deployment = Deployment::from_env().context("opening the deployment")?;
    let ports = ImaginatorPorts::open(&deployment, config.wake_on_due_frames)
        .context("opening the imaginator's ports")?;
    ports
        .heartbeat()
        .starting("loading the goal producer")
        .context("reporting the start")?;
    let w = &config.weights_dir;
    let policy_net = w.join("policy_net.safetensors");
    let mut producer: Box<dyn Producer> = match config.producer {
        GoalProducer::Delay => Box::new(Delay::new(Duration::from_millis(config.delay_ms))),
        GoalProducer::Noise => {
            let (dim, std) = noise_std(&policy_net.with_extension("json"))?;
            Box::new(Noise::new(dim, std, config.seed))
        }
        GoalProducer::TextPrior => Box::new(TextPriorProducer::open(
            &minilm_dir(&config)?,
            &w.join("text_prior.safetensors"),
        )?),
        GoalProducer::Memory => Box::new(MemoryProducer::open(
            &minilm_dir(&config)?,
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
            &minilm_dir(&config)?,
            w,
            Some(decoding(&config)?),
            config.every,
            match config.goal_generator {
                Some(path) => path,
                None => chosen_goal_path(w)?,
            },
        )?),
        GoalProducer::LatentDiffusion => Box::new(LatentDiffusionProducer::open(
            &minilm_dir(&config)?,
            w,
            Some(sampling(&config)?),
            config.every,
            config.seed,
        )?),
        GoalProducer::Python => return Err(NotHere(GoalProducer::Python.name()).into()),
    };
    if config.slowdown > 1.0 {
        producer = Box::new(coi_imaginator::slowed::Slowed::new(
            producer,
            config.slowdown,
        ));
    }
    let schedule = match (config.continuous, config.adaptive) {
        (true, _) => Schedule::Continuous,
        (false, Some(refresh)) => Schedule::Adaptive(refresh),
        (false, None) => Schedule::Every(config.every.max(1)),
    };
    let (produced, refreshes) =
        coi_imaginator::proc::run(&ports, producer.as_mut(), schedule).context("imagining")?;
    eprintln!("imaginator-proc: {produced} goals published");
    if let Schedule::Adaptive(_) = schedule {
        eprintln!(
            "imaginator-proc: adaptive refresh: {} on a reached goal ({} of them copies of their frame in φ), {} on a stale one; distance to the goal as a share of the distance at its source frame, by age: {}",
            refreshes.reached,
            refreshes.copies,
            refreshes.stale,
            refreshes.shares()
        );
    }
    Ok(())
}
