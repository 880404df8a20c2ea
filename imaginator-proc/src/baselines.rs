//! Goal producers that make goals without imagining (the paper's baselines), plus the
//! privileged oracle. Each writes the PolicyNet's goal embedding; the image it publishes is
//! what it looked at (or black when it has none).

use std::path::Path;

use candle_core::{Device, Tensor};
use coi_models::{Memory, PolicyNet, TextEncoder, TextPrior, WeightsError};
use coi_protocol::payload::{Frame, GoalProducer, OracleFrame};
use coi_protocol::{PortError, Receiver};
use rand::{Rng, SeedableRng, rngs::SmallRng};

use crate::producer::{Output, ProduceError, Producer};

fn failed(e: impl std::fmt::Display) -> ProduceError {
    ProduceError(e.to_string())
}

fn write(out: &mut Output<'_>, embedding: &[f32]) -> usize {
    out.embedding[..embedding.len()].copy_from_slice(embedding);
    embedding.len()
}

/// φ(frame) with the PolicyNet's goal encoder.
pub(crate) fn embed_frame(net: &PolicyNet, pixels: &[u8]) -> Result<Vec<f32>, ProduceError> {
    let t = Tensor::from_slice(pixels, (1, 64, 64, 3), &Device::Cpu).map_err(failed)?;
    net.embed_goal(&t)
        .and_then(|e| e.squeeze(0))
        .and_then(|e| e.to_vec1::<f32>())
        .map_err(failed)
}

/// `noise`: random goal embeddings, N(0, σ²) per entry with σ of real goal embeddings.
#[derive(Debug)]
pub struct Noise {
    dim: usize,
    std: f32,
    rng: SmallRng,
}

impl Noise {
    /// σ and the size come from the PolicyNet's card (`policy_net.json`).
    pub fn new(dim: usize, std: f32, seed: u64) -> Self {
        Self {
            dim,
            std,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    /// One N(0, σ²) draw.
    fn normal(&mut self) -> f32 {
        self.std * standard_normal(&mut self.rng)
    }
}

/// One N(0, 1) draw (Box–Muller).
pub(crate) fn standard_normal(rng: &mut SmallRng) -> f32 {
    let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

impl Producer for Noise {
    fn kind(&self) -> GoalProducer {
        GoalProducer::Noise
    }

    fn produce(&mut self, _: &Frame, _: &str, mut out: Output<'_>) -> Result<usize, ProduceError> {
        let e: Vec<f32> = (0..self.dim).map(|_| self.normal()).collect();
        out.pixels.fill(0);
        Ok(write(&mut out, &e))
    }
}

/// `text-prior`: STEVE-1(text), the instruction's embedding through the CVAE decoder; the
/// frame is ignored.
#[derive(Debug)]
pub struct TextPriorProducer {
    text: TextEncoder,
    prior: TextPrior,
}

impl TextPriorProducer {
    /// Opens MiniLM in `minilm` and the prior at `weights`.
    pub fn open(minilm: &Path, weights: &Path) -> Result<Self, WeightsError> {
        Ok(Self {
            text: TextEncoder::open(minilm)?,
            prior: TextPrior::open(weights)?,
        })
    }
}

impl Producer for TextPriorProducer {
    fn kind(&self) -> GoalProducer {
        GoalProducer::TextPrior
    }

    fn produce(
        &mut self,
        _: &Frame,
        instruction: &str,
        mut out: Output<'_>,
    ) -> Result<usize, ProduceError> {
        let t = self.text.embed(instruction).map_err(failed)?;
        let t = Tensor::from_slice(&t, (1, t.len()), &Device::Cpu).map_err(failed)?;
        let e = self
            .prior
            .forward(&t)
            .and_then(|e| e.squeeze(0))
            .and_then(|e| e.to_vec1::<f32>())
            .map_err(failed)?;
        out.pixels.fill(0);
        Ok(write(&mut out, &e))
    }
}

/// `memory`: the Multi-Modal Memory, closest instruction then closest observation.
#[derive(Debug)]
pub struct MemoryProducer {
    text: TextEncoder,
    net: PolicyNet,
    memory: Memory,
}

impl MemoryProducer {
    /// Opens MiniLM, the PolicyNet (for φ of the current frame) and the memory.
    pub fn open(minilm: &Path, policy_net: &Path, memory: &Path) -> Result<Self, WeightsError> {
        Ok(Self {
            text: TextEncoder::open(minilm)?,
            net: PolicyNet::open(policy_net)?,
            memory: Memory::open(memory)?,
        })
    }
}

impl Producer for MemoryProducer {
    fn kind(&self) -> GoalProducer {
        GoalProducer::Memory
    }

    fn produce(
        &mut self,
        frame: &Frame,
        instruction: &str,
        mut out: Output<'_>,
    ) -> Result<usize, ProduceError> {
        let t = self.text.embed(instruction).map_err(failed)?;
        let f = embed_frame(&self.net, &frame.pixels)?;
        let goal = self.memory.retrieve(&t, &f).to_vec();
        out.pixels.copy_from_slice(&frame.pixels);
        Ok(write(&mut out, &goal))
    }
}

/// `oracle` (evaluation only): φ of the frame the expert reaches on a copy of the world,
/// published by env-bridge (`--oracle`); the newest one not after the frame imagined from.
#[derive(Debug)]
pub struct OracleProducer {
    net: PolicyNet,
    frames: Receiver<OracleFrame>,
    newest: Option<Box<OracleFrame>>,
}

impl OracleProducer {
    /// Reads oracle frames from `frames`; φ from the PolicyNet at `policy_net`.
    pub fn open(policy_net: &Path, frames: Receiver<OracleFrame>) -> Result<Self, WeightsError> {
        Ok(Self {
            net: PolicyNet::open(policy_net)?,
            frames,
            newest: None,
        })
    }

    fn receive(&mut self) -> Result<(), PortError> {
        self.frames.drain_events()?;
        while let Some(s) = self.frames.receive()? {
            self.newest = Some(Box::new(*s));
        }
        Ok(())
    }
}

impl Producer for OracleProducer {
    fn kind(&self) -> GoalProducer {
        GoalProducer::Oracle
    }

    fn produce(
        &mut self,
        frame: &Frame,
        _: &str,
        mut out: Output<'_>,
    ) -> Result<usize, ProduceError> {
        self.receive().map_err(failed)?;
        let Some(oracle) = self
            .newest
            .as_deref()
            .filter(|o| o.source_episode == frame.episode && o.source_step <= frame.step)
        else {
            // No look-ahead for this episode yet: no goal (the policy acts unconditionally).
            out.pixels.copy_from_slice(&frame.pixels);
            return Ok(0);
        };
        let e = embed_frame(&self.net, &oracle.pixels)?;
        out.pixels.copy_from_slice(&oracle.pixels);
        // Under load the frame handed over may be newer than the step the look-ahead was
        // made at: the goal says which step it comes from.
        *out.source_step = oracle.source_step;
        Ok(write(&mut out, &e))
    }

    fn frame_embedding(&self, pixels: &[u8]) -> Result<Option<Vec<f32>>, ProduceError> {
        embed_frame(&self.net, pixels).map(Some)
    }
}
