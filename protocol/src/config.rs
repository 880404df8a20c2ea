//! Settings that the supervisor writes and a process reads, typed once for both sides, so
//! the `coi` binary can build them without linking the process that runs them (env-bridge
//! links Python, policy-proc links candle).
//!
//! Each process has one config ([`EnvBridgeConfig`], [`PolicyProcConfig`],
//! [`ImaginatorProcConfig`]): the supervisor builds it from the task file and hands it over
//! once, as JSON in the process's `--config` argument; the process reads it once. Every field
//! has a default, so `--config '{}'` (or no `--config`) runs a process by hand.

use std::path::PathBuf;

use coi_world::{Pacing, Rules};
use serde::{Deserialize, Serialize};

use crate::payload::GoalProducer;

/// Who draws env-bridge's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Render {
    /// env-bridge's Rust renderer, from the world's state (bit-identical to Crafter's, faster).
    #[default]
    Rust,
    /// Crafter's own `Env.render` (numpy and Pillow), for comparison.
    Crafter,
}

/// When and how far env-bridge's privileged oracle looks ahead (the expert's frame
/// `horizon` steps later, on a fork of the world).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct OracleConfig {
    /// Make an oracle frame on every step that is a multiple of this.
    pub every: u64,
    /// Expert steps on the copy.
    pub horizon: u64,
}

/// The guidance scale of policy-proc's committed PolicyNet: 1, one pass per frame. Its weights
/// are the guided policy (scale 2) distilled into the plain one, chosen on the validation split
/// and on training seeds (see `models/weights/policy_net.md`); a larger scale still works.
pub const DEFAULT_GUIDANCE: f64 = 1.0;

/// How imaginator-proc's `coi` producer turns an imagination into the goal the PolicyNet
/// follows (a task file's `imaginator.goal_generator`; by default what `goal_generator.json` chose: on validation,
/// then in closed loop on training seeds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalPath {
    /// φ(imagination) as it is (the PolicyNet's own goal encoder on the imagined frame).
    Identity,
    /// The learned Goal Generator: a CVAE decoder at z = 0 from φ(imagination), φ(frame) and
    /// the instruction.
    Cvae,
}

impl GoalPath {
    /// Its name on command lines and in task files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Identity => "identity",
            Self::Cvae => "cvae",
        }
    }
}

impl std::str::FromStr for GoalPath {
    type Err = String;

    fn from_str(name: &str) -> Result<Self, String> {
        [Self::Identity, Self::Cvae]
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| format!("no goal path {name:?}; identity or cvae"))
    }
}

/// Threads candle's CPU kernels use, by default, in a coi process: one. At batch 1 these
/// networks run slower on two threads than on one (PolicyNet act p50 2.33 vs 1.77 ms, `coi
/// bench`'s figures), and the second core belongs to the other process of the pair.
pub const DEFAULT_THREADS: usize = 1;

/// env-bridge's whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvBridgeConfig {
    /// Seed of the first episode; episode `e` uses `seed + e`.
    pub seed: u64,
    /// Episodes to run before exiting (indices `first_episode..episodes`).
    pub episodes: u64,
    /// Index of the first episode to run (a restarted bridge resumes where it died).
    pub first_episode: u64,
    /// World rules.
    pub rules: Rules,
    /// Pacing.
    pub pacing: Pacing,
    /// Where episodes are recorded (one folder each); `None` records nothing.
    pub record_dir: Option<PathBuf>,
    /// Steps per chunk file.
    pub chunk_steps: usize,
    /// Lockstep only: also wait (within the same deadline) for the supervisor's `Tick` of
    /// each step, so instruction switches land on the same step in every run.
    pub await_supervisor: bool,
    /// Evaluation only: publish the privileged oracle's look-ahead frames (and record them).
    pub oracle: Option<OracleConfig>,
    /// DAgger: record at every state the scripted expert's action under the instruction in
    /// force, a privileged label the policy never sees (always recorded with the oracle on).
    pub labels: bool,
    /// DAgger only (with `labels`): where the policy's move would step onto lava, the expert's
    /// label is executed instead, so a rollout goes on past the policy's fatal mistake and the
    /// states around lava get labelled (the recording keeps the action executed).
    pub guard_lava: bool,
    /// Who draws the frames.
    pub render: Render,
    /// Also wake receivers on [`crate::FRAME_DUE`] for the frame of every this many steps and
    /// each episode's first and last: the frames an imaginator-proc imagining every k frames
    /// takes, so it sleeps through the rest. 0: nobody waits on it (no imaginator, one on
    /// another host, one that looks at every frame).
    pub frame_due_every: u64,
}

impl Default for EnvBridgeConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            episodes: 1,
            first_episode: 0,
            rules: Rules::default(),
            pacing: Pacing::default(),
            record_dir: None,
            chunk_steps: 64,
            await_supervisor: false,
            oracle: None,
            labels: false,
            guard_lava: false,
            render: Render::default(),
            frame_due_every: 0,
        }
    }
}

/// Which policy plugin acts in policy-proc, with its own settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PolicyPlugin {
    /// The scripted expert on the privileged world state.
    Expert {
        /// Fight, drink, eat and sleep when needed.
        #[serde(default)]
        survival: bool,
    },
    /// Uniformly random actions (seeded by the config's `seed`). A struct variant, so that
    /// serde refuses another plugin's settings here too (a unit variant would ignore them).
    Random {},
    /// The learned PolicyNet on the frame and the newest goal (candle).
    PolicyNet {
        /// The weights (`.safetensors` with its `.json` card beside it).
        #[serde(default = "policy_net_weights")]
        weights: PathBuf,
        /// Classifier-free guidance scale (1: the plain conditional policy, one pass).
        #[serde(default = "default_guidance")]
        guidance: f64,
        /// Take the most likely action instead of sampling.
        #[serde(default)]
        greedy: bool,
    },
}

impl PolicyPlugin {
    /// The committed PolicyNet with its defaults (`models/weights`, the default guidance,
    /// sampling).
    pub fn policy_net() -> Self {
        Self::PolicyNet {
            weights: policy_net_weights(),
            guidance: DEFAULT_GUIDANCE,
            greedy: false,
        }
    }
}

fn policy_net_weights() -> PathBuf {
    "models/weights/policy_net.safetensors".into()
}

fn default_guidance() -> f64 {
    DEFAULT_GUIDANCE
}

/// policy-proc's whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyProcConfig {
    /// The plugin that acts.
    pub policy: PolicyPlugin,
    /// Seed of the random policy, of the PolicyNet's sampling and of the perturbations.
    pub seed: u64,
    /// Share of steps (0..1) replaced by bursts of random actions, recorded as perturbed.
    pub perturb: f64,
    /// Synchronous baseline (the paper's Algorithm 2): every k frames wait for the goal
    /// imagined from that very frame. `None` (the coi design) never waits.
    pub sync_every: Option<u64>,
    /// Longest synchronous wait, milliseconds.
    pub sync_timeout_ms: u64,
    /// Threads of candle's CPU kernels.
    pub threads: usize,
}

impl Default for PolicyProcConfig {
    fn default() -> Self {
        Self {
            policy: PolicyPlugin::Expert { survival: false },
            seed: 0,
            perturb: 0.0,
            sync_every: None,
            sync_timeout_ms: 5000,
            threads: DEFAULT_THREADS,
        }
    }
}

/// imaginator-proc's whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImaginatorProcConfig {
    /// The goal producer plugin.
    pub producer: GoalProducer,
    /// `delay`: CPU time burnt per imagination, milliseconds.
    pub delay_ms: u64,
    /// Imagine at most every k frames.
    pub every: u64,
    /// Imagine back to back instead of every k frames.
    pub continuous: bool,
    /// `coi`, `latent-diffusion`, `oracle`: imagine again when the goal is reached or stale,
    /// instead of every k frames (`every` stays how far ahead to imagine).
    pub adaptive: Option<AdaptiveRefresh>,
    /// Folder of the learned weights.
    pub weights_dir: PathBuf,
    /// Folder of all-MiniLM-L6-v2 (`None`: the project venv's).
    pub minilm: Option<PathBuf>,
    /// Seed of the noise producer and of latent-diffusion's starting noise.
    pub seed: u64,
    /// Threads of candle's CPU kernels.
    pub threads: usize,
    /// `coi`: how an imagination becomes the goal (`None`: what `goal_generator.json` chose).
    pub goal_generator: Option<GoalPath>,
    /// `coi`: unmasking rounds; `latent-diffusion`: DDIM steps (`None`: the card's).
    pub imagine_steps: Option<usize>,
    /// `coi`, `latent-diffusion`: guidance on the instruction (`None`: the card's).
    pub text_scale: Option<f32>,
    /// `coi`, `latent-diffusion`: guidance on the current frame (`None`: the card's).
    pub image_scale: Option<f32>,
    /// `coi`: least probability of a changed inventory count for the imagination to change
    /// it (`None`: the card's).
    pub change_threshold: Option<f32>,
    /// `python`: the plugin class, `module:Class` (importable from the venv).
    pub plugin: Option<String>,
    /// Make every imagination this many times slower (at least 1: as measured), by sleeping
    /// after it: what a slower imaginator would cost the agent.
    pub slowdown: f64,
    /// Wake for the frames env-bridge marks due ([`EnvBridgeConfig::frame_due_every`]) instead
    /// of for every frame: with a fixed k and env-bridge on this host.
    pub wake_on_due_frames: bool,
}

/// Adaptive refresh: imagine again once the policy has reached the goal in force (by the
/// distance between φ of the newest frame and the goal), or once that goal is stale, instead
/// of every k frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveRefresh {
    /// Reached: ‖φ(frame) − goal‖ is at most this share of ‖φ(source frame) − goal‖, the
    /// distance when the goal was made (0 < reach < 1).
    pub reach: f32,
    /// Stale: the goal is made from a frame this many steps back (at least 1).
    pub stale: u64,
}

impl Default for ImaginatorProcConfig {
    fn default() -> Self {
        Self {
            producer: GoalProducer::Delay,
            delay_ms: 100,
            every: 25,
            continuous: false,
            adaptive: None,
            weights_dir: "models/weights".into(),
            minilm: None,
            seed: 0,
            threads: DEFAULT_THREADS,
            goal_generator: None,
            imagine_steps: None,
            text_scale: None,
            image_scale: None,
            change_threshold: None,
            plugin: None,
            slowdown: 1.0,
            wake_on_due_frames: false,
        }
    }
}

/// Which end of a link a link process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkEnd {
    /// On the acting host: connects to the remote end (and keeps retrying while it is away).
    #[default]
    Local,
    /// On the remote host: listens where the local end connects.
    Remote,
}

/// A link process's whole configuration (`python -m coi_plugins.link --config JSON`): which of
/// its deployment's services it carries to zenoh and which it brings from zenoh into its
/// deployment, byte for byte.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// Which end.
    pub end: LinkEnd,
    /// zenoh key prefix shared by both ends: service `s` travels as `coi/<key>/<s>`, so
    /// deployments on one zenoh network never mix (the acting host's deployment name).
    pub key: String,
    /// The remote end's zenoh endpoint (e.g. `tcp/10.0.0.2:7447`): it listens there, the local
    /// end connects there.
    pub endpoint: String,
    /// Services read from this host's deployment and put on zenoh (`Topic::SERVICE` names).
    pub send: Vec<String>,
    /// Services taken from zenoh and published into this host's deployment.
    pub receive: Vec<String>,
    /// How long the link may stay silent before zenoh drops the session and reconnects, ms
    /// (zenoh's lease).
    pub lease_ms: u64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            end: LinkEnd::Local,
            key: String::new(),
            endpoint: String::new(),
            send: Vec::new(),
            receive: Vec::new(),
            lease_ms: 10_000,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_config_is_the_defaults_and_a_misspelt_field_is_refused() {
        let from_json = |text: &str| -> Result<EnvBridgeConfig, String> {
            serde_json::from_str(text).map_err(|e| e.to_string())
        };
        assert_eq!(from_json("{}"), Ok(EnvBridgeConfig::default()));
        let refusal = from_json(r#"{"chunk_step": 8}"#).expect_err("a misspelt field");
        assert!(refusal.contains("chunk_step"), "{refusal}");
        let policy: PolicyProcConfig =
            serde_json::from_str(r#"{"policy": {"kind": "policy-net"}}"#).expect("policy-net");
        assert_eq!(policy.policy, PolicyPlugin::policy_net());
        let refused = serde_json::from_str::<PolicyProcConfig>(
            r#"{"policy": {"kind": "random", "guidance": 2}}"#,
        );
        assert!(refused.is_err(), "a setting of another plugin");
        let imaginator: ImaginatorProcConfig =
            serde_json::from_str(r#"{"producer": "coi", "goal_generator": "identity"}"#)
                .expect("coi");
        assert_eq!(imaginator.producer, GoalProducer::Imaginator);
        assert_eq!(imaginator.goal_generator, Some(GoalPath::Identity));
    }
}
