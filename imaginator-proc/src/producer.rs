//! The goal producer plugin interface.

use coi_protocol::payload::{FRAME_BYTES, Frame, GOAL_MAX_DIM, GoalProducer};

/// What a producer writes: the imagined image and the goal embedding, in place in loaned
/// samples.
#[derive(Debug)]
pub struct Output<'a> {
    /// Imagined 64×64 RGB image, `[y][x][c]`.
    pub pixels: &'a mut [u8; FRAME_BYTES],
    /// Goal embedding buffer; the producer returns how many entries it wrote.
    pub embedding: &'a mut [f32; GOAL_MAX_DIM],
    /// Step of the frame the goal was made from: set to the frame's own step; a producer that
    /// made it from an earlier frame of the episode (the oracle's newest look-ahead) says so,
    /// and the goal and imagination carry that step.
    pub source_step: &'a mut u64,
}

/// Why a producer failed.
#[derive(Debug, thiserror::Error)]
#[error("goal producer failed: {0}")]
pub struct ProduceError(pub String);

/// A goal producer: (frame, instruction) → imagination + goal embedding.
pub trait Producer {
    /// What to put in `Goal::producer`.
    fn kind(&self) -> GoalProducer;

    /// Imagines from `frame` for `instruction`, returning the embedding's length.
    fn produce(
        &mut self,
        frame: &Frame,
        instruction: &str,
        out: Output<'_>,
    ) -> Result<usize, ProduceError>;

    /// φ of a frame, in the space of this producer's goals (what adaptive refresh measures
    /// the policy's progress in); `None` for a producer that has no φ.
    fn frame_embedding(&self, _pixels: &[u8]) -> Result<Option<Vec<f32>>, ProduceError> {
        Ok(None)
    }
}

/// An Imaginator and its Goal Generator: `coi` and `latent-diffusion`. Every one is a
/// [`Producer`].
pub trait FrameImaginator {
    /// What to put in `Goal::producer`.
    fn kind(&self) -> GoalProducer;

    /// The imagined frame (`[y][x][c]`, lit as `pixels`) for `pixels` and `instruction`.
    fn imagine_frame(
        &mut self,
        pixels: &[u8],
        instruction: &str,
        out: &mut [u8],
    ) -> Result<(), ProduceError>;

    /// The goal the PolicyNet follows for the frame `imagined` from `pixels` for `instruction`.
    fn goal_of(
        &self,
        pixels: &[u8],
        instruction: &str,
        imagined: &[u8],
    ) -> Result<Vec<f32>, ProduceError>;

    /// φ of `pixels`: the PolicyNet's goal encoder, whose space every goal is in.
    fn embed(&self, pixels: &[u8]) -> Result<Vec<f32>, ProduceError>;
}

impl<T: FrameImaginator> Producer for T {
    fn kind(&self) -> GoalProducer {
        FrameImaginator::kind(self)
    }

    fn produce(
        &mut self,
        frame: &Frame,
        instruction: &str,
        out: Output<'_>,
    ) -> Result<usize, ProduceError> {
        self.imagine_frame(&frame.pixels, instruction, out.pixels)?;
        let e = self.goal_of(&frame.pixels, instruction, out.pixels)?;
        out.embedding[..e.len()].copy_from_slice(&e);
        Ok(e.len())
    }

    fn frame_embedding(&self, pixels: &[u8]) -> Result<Option<Vec<f32>>, ProduceError> {
        self.embed(pixels).map(Some)
    }
}
