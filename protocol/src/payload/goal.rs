use iceoryx2::prelude::*;

/// Largest goal embedding dimension the contract carries.
pub const GOAL_MAX_DIM: usize = 1024;

/// Which goal producer imaginator-proc runs (task files and `--producer` name it), and which
/// made a goal ([`Goal::producer`] stores it as `u32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u32)]
pub enum GoalProducer {
    /// The learned Imaginator + Goal Generator (named `coi`).
    #[serde(rename = "coi")]
    Imaginator = 1,
    /// Stand-in for tests and benchmarks: burns CPU for a fixed time, then republishes the
    /// frame it was given as the "imagination" (its goal embedding is empty).
    #[default]
    Delay = 2,
    /// Text-only goal prior (STEVE-1 text CVAE).
    TextPrior = 3,
    /// Retrieval from multi-modal memory.
    Memory = 4,
    /// Random noise goals.
    Noise = 5,
    /// Privileged oracle: the frame the expert reaches k steps ahead.
    Oracle = 6,
    /// The paper's Imaginator design (VAE + latent UNet, InstructPix2Pix conditioning), the
    /// reference for `coi`.
    LatentDiffusion = 7,
    /// A Python plugin (`coi_plugins.worker`, which takes imaginator-proc's place; the task file
    /// names its class).
    Python = 8,
}

impl GoalProducer {
    /// Every producer.
    pub const ALL: [GoalProducer; 8] = [
        Self::Imaginator,
        Self::LatentDiffusion,
        Self::Delay,
        Self::TextPrior,
        Self::Memory,
        Self::Noise,
        Self::Oracle,
        Self::Python,
    ];

    /// The name task files and `--producer` use.
    pub fn name(self) -> &'static str {
        match self {
            Self::Imaginator => "coi",
            Self::Delay => "delay",
            Self::TextPrior => "text-prior",
            Self::Memory => "memory",
            Self::Noise => "noise",
            Self::Oracle => "oracle",
            Self::LatentDiffusion => "latent-diffusion",
            Self::Python => "python",
        }
    }

    /// Decodes the `u32` stored in [`Goal::producer`].
    pub fn from_u32(value: u32) -> Option<Self> {
        Some(match value {
            1 => Self::Imaginator,
            2 => Self::Delay,
            3 => Self::TextPrior,
            4 => Self::Memory,
            5 => Self::Noise,
            6 => Self::Oracle,
            7 => Self::LatentDiffusion,
            8 => Self::Python,
            _ => return None,
        })
    }
}

impl std::str::FromStr for GoalProducer {
    type Err = String;

    fn from_str(name: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|p| p.name()).collect();
                format!("no goal producer {name:?}; one of {}", names.join(", "))
            })
    }
}

/// A goal embedding for the policy, published by `imaginator-proc` on service `coi/goal`
/// (history 1, so a restarted policy gets the newest goal at once).
///
/// Size 4,144 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Goal")]
#[repr(C)]
pub struct Goal {
    /// Offset 0, `u64`. Sequence number, increasing across restarts of the producer (it starts from
    /// the newest sequence it can still see), never 0 and never [`crate::payload::NO_GOAL`].
    pub seq: u64,
    /// Offset 8, `u64`. Episode of the frame the goal was made from.
    pub source_episode: u64,
    /// Offset 16, `u64`. Step of the frame the goal was made from.
    pub source_step: u64,
    /// Offset 24, `u64`. When the producer published it, monotonic ns.
    pub published_ns: u64,
    /// Offset 32, `u32`. Instruction id the goal was made for.
    pub instruction_id: u32,
    /// Offset 36, `u32`. [`GoalProducer`] as its `u32` value.
    pub producer: u32,
    /// Offset 40, `u32`. Number of valid entries in `embedding`, `0..=1024`; 0 means "no embedding"
    /// (the policy then acts unconditionally).
    pub dim: u32,
    /// Offset 44, `u32`. Padding, always 0.
    pub reserved: u32,
    /// Offset 48, `[f32; 1024]`. The embedding; entries at `dim..` are 0. Finite f32 values. For
    /// the PolicyNet it is a *spatial* goal: φ(goal frame) as a `C × 9 × 9` map over Crafter's 9×9
    /// tile grid (row-major cells, the player's tile at row 3, column 4), flattened channel-major
    /// (`embedding[c·81 + row·9 + col]`); `C` and `dim = C·81` are in the policy's
    /// `policy_net.json` (`config.goal_channels`, `config.goal_dim`).
    pub embedding: [f32; GOAL_MAX_DIM],
}

assert_layout!(Goal, size 4_144, align 8, {
    seq: 0,
    source_episode: 8,
    source_step: 16,
    published_ns: 24,
    instruction_id: 32,
    producer: 36,
    dim: 40,
    reserved: 44,
    embedding: 48,
});

impl Goal {
    /// The valid part of the embedding (clamped to the maximum if `dim` is corrupt).
    pub fn embedding(&self) -> &[f32] {
        &self.embedding[..(self.dim as usize).min(GOAL_MAX_DIM)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn producer_names_parse_back_and_match_the_payload_codes() {
        for p in GoalProducer::ALL {
            assert_eq!(p.name().parse::<GoalProducer>(), Ok(p));
            assert_eq!(GoalProducer::from_u32(p as u32), Some(p));
        }
        assert_eq!("coi".parse(), Ok(GoalProducer::Imaginator));
        let err = "imaginator"
            .parse::<GoalProducer>()
            .expect_err("not a name");
        assert!(err.contains("text-prior"), "{err}");
    }
}
