//! `delay`: a stand-in producer for tests and benchmarks only. It burns CPU for a fixed time
//! (competing for cores as a real model does), then republishes the frame it was given as
//! the "imagination", with an empty goal embedding. It imagines nothing.

use std::time::{Duration, Instant};

use coi_protocol::payload::{Frame, GoalProducer};

use crate::producer::{Output, ProduceError, Producer};

/// Burns `cost` of CPU per imagination, then echoes the frame.
#[derive(Debug)]
pub struct Delay {
    cost: Duration,
}

impl Delay {
    /// A stand-in costing `cost` per imagination.
    pub fn new(cost: Duration) -> Self {
        Self { cost }
    }
}

impl Producer for Delay {
    fn kind(&self) -> GoalProducer {
        GoalProducer::Delay
    }

    fn produce(
        &mut self,
        frame: &Frame,
        _instruction: &str,
        out: Output<'_>,
    ) -> Result<usize, ProduceError> {
        let start = Instant::now();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        while start.elapsed() < self.cost {
            for _ in 0..1000 {
                x = std::hint::black_box(x.rotate_left(5) ^ x.wrapping_mul(0x2545_f491_4f6c_dd1d));
            }
        }
        std::hint::black_box(x);
        out.pixels.copy_from_slice(&frame.pixels);
        Ok(0)
    }
}
