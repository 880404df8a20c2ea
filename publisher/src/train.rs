//! `coi train <model>`: runs the PyTorch trainer of the `training/` package in the project's
//! venv, so nobody has to remember the Python invocation.

use std::process::{Command, ExitCode};

use anyhow::{Context, bail};
use coi_protocol::PythonEnv;

/// What can be trained, and the module that trains it.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Model {
    /// The goal-conditioned PolicyNet and its goal encoder (behaviour cloning, hindsight goals).
    PolicyNet,
    /// The all-MiniLM-L6-v2 embeddings of every instruction phrasing (a cache, no training).
    InstructionEmbeddings,
    /// The text-only goal prior (CVAE text → goal embedding); needs the PolicyNet.
    TextPrior,
    /// The multi-modal memory of the `memory` baseline; needs the PolicyNet.
    Memory,
    /// The tile tokenizer (codebook over play frames) and every split's token cache.
    Tiles,
    /// The `coi` Imaginator (discrete diffusion over tile tokens); needs the tiles.
    Imaginator,
    /// The `latent-diffusion` Imaginator (VAE + latent UNet, the paper's design), stage `vae`
    /// then `unet`; needs the tiles.
    LatentDiffusion,
    /// The Goal Generator (CVAE from imagination, frame and instruction to the goal), stage
    /// `prepare` then `train`; needs the Imaginator and the PolicyNet.
    GoalGenerator,
}

impl Model {
    fn module(self) -> &'static str {
        match self {
            Model::PolicyNet => "coi_training.train_policy",
            Model::InstructionEmbeddings => "coi_training.embed_instructions",
            Model::TextPrior => "coi_training.train_text_prior",
            Model::Memory => "coi_training.build_memory",
            Model::Tiles => "coi_training.tokenize_play",
            Model::Imaginator => "coi_training.train_imaginator",
            Model::LatentDiffusion => "coi_training.train_latent_diffusion",
            Model::GoalGenerator => "coi_training.train_goal_generator",
        }
    }
}

/// Runs the trainer of `model` with `args` passed through; returns its exit status.
pub fn train(model: Model, args: &[String]) -> anyhow::Result<ExitCode> {
    let venv = PythonEnv::locate().map_err(anyhow::Error::msg)?;
    let python = venv.root.join("bin/python");
    let has_torch = Command::new(&python)
        .args(["-c", "import torch, safetensors, tokenizers"])
        .status()
        .with_context(|| format!("starting {}", python.display()))?;
    if !has_torch.success() {
        bail!(
            "the training packages are not installed in {}: run ./setup.sh --training",
            venv.root.display()
        );
    }
    let status = Command::new(&python)
        .arg("-m")
        .arg(model.module())
        .args(args)
        .status()
        .with_context(|| format!("running {}", model.module()))?;
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        _ => ExitCode::FAILURE,
    })
}
