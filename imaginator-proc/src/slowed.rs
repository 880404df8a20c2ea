//! `imaginator.slowdown`: any producer made k times slower, for measuring what a slower
//! imaginator (a bigger model, a busier or farther host) costs the agent. After each
//! imagination it sleeps (k − 1) times what the imagination took: the goal comes k times later,
//! and the core stays free for the policy, as it would while a remote host works.

use std::time::Instant;

use coi_protocol::payload::{Frame, GoalProducer};

use crate::producer::{Output, ProduceError, Producer};

/// `inner`, `factor` times slower.
pub struct Slowed {
    inner: Box<dyn Producer>,
    factor: f64,
}

impl std::fmt::Debug for Slowed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slowed")
            .field("inner", &self.inner.kind())
            .field("factor", &self.factor)
            .finish()
    }
}

impl Slowed {
    /// `inner` slowed by `factor` (at least 1).
    pub fn new(inner: Box<dyn Producer>, factor: f64) -> Self {
        Self {
            inner,
            factor: factor.max(1.0),
        }
    }
}

impl Producer for Slowed {
    fn kind(&self) -> GoalProducer {
        self.inner.kind()
    }

    fn produce(
        &mut self,
        frame: &Frame,
        instruction: &str,
        out: Output<'_>,
    ) -> Result<usize, ProduceError> {
        let started = Instant::now();
        let dim = self.inner.produce(frame, instruction, out)?;
        std::thread::sleep(started.elapsed().mul_f64(self.factor - 1.0));
        Ok(dim)
    }

    fn frame_embedding(&self, pixels: &[u8]) -> Result<Option<Vec<f32>>, ProduceError> {
        self.inner.frame_embedding(pixels)
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::delay::Delay;

    #[test]
    fn a_slowed_producer_takes_its_factor_times_as_long() {
        // SAFETY: Frame is plain old data: all-zero bytes are valid.
        let frame: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        let mut pixels = [0u8; coi_protocol::payload::FRAME_BYTES];
        let mut embedding = [0f32; coi_protocol::payload::GOAL_MAX_DIM];
        let mut source_step = 0;
        let cost = Duration::from_millis(20);
        let mut slowed = Slowed::new(Box::new(Delay::new(cost)), 3.0);
        let started = Instant::now();
        let out = Output {
            pixels: &mut pixels,
            embedding: &mut embedding,
            source_step: &mut source_step,
        };
        slowed.produce(&frame, "chop a tree", out).expect("produce");
        // Three times the cost, give or take a scheduler's tick.
        assert!(started.elapsed() >= cost * 3, "{:?}", started.elapsed());
        assert_eq!(slowed.kind(), GoalProducer::Delay);
    }
}
