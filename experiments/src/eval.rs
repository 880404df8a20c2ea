//! `coi eval`: the programmatic evaluation in the manner of the paper's Table 10, on Crafter,
//! through the real runtime. Every (task, method) pair is one `coi run` session over the same
//! evaluation seeds; sessions run in parallel (one per core) and a finished pair is kept, so
//! an interrupted evaluation resumes.

mod chart;
mod student_t;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use coi_dataset::index::{read_json, write_json};
use coi_dataset::{DAGGER_SEEDS, EVALUATION_SEEDS};
use coi_protocol::config::{GoalPath, OracleConfig};
use coi_protocol::payload::GoalProducer;
use coi_recording::{Episode, list_episodes};
use coi_world::{Pacing, Rules, Task, WorldView};
use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::workers;
use coi_runtime::results::Spread;
use coi_runtime::session::{self, RunOptions};
use coi_runtime::task::{
    ExpertConfig, ImaginatorSpec, InstructionSpec, PolicyKind, PolicySpec, TaskFile,
};

/// An evaluation task: a preset over a `coi_world::Task` (its metric), with the instruction
/// given and the rules it runs under.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum EvalTask {
    /// Go explore: the largest distance from spawn, in a world too large for its edge to cap it.
    Explore,
    /// Collect saplings.
    Sapling,
    /// Chop trees.
    Wood,
    /// Drink water.
    Drink,
    /// Mine stone, starting with a wood pickaxe.
    Stone,
}

impl EvalTask {
    /// All tasks, in table order.
    pub const ALL: [EvalTask; 5] = [
        Self::Explore,
        Self::Sapling,
        Self::Wood,
        Self::Drink,
        Self::Stone,
    ];

    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Explore => "explore",
            Self::Sapling => "collect sapling",
            Self::Wood => "collect wood",
            Self::Drink => "drink water",
            Self::Stone => "collect stone",
        }
    }

    pub(crate) fn slug(self) -> &'static str {
        match self {
            Self::Explore => "explore",
            Self::Sapling => "sapling",
            Self::Wood => "wood",
            Self::Drink => "drink",
            Self::Stone => "stone",
        }
    }

    /// The instruction given (a train phrasing of the event).
    pub fn instruction(self) -> &'static str {
        match self {
            Self::Explore => "go explore",
            Self::Sapling => "collect a sapling",
            Self::Wood => "chop a tree",
            Self::Drink => "drink water",
            Self::Stone => "collect stone",
        }
    }

    /// The task's first held-out phrasing: never seen in training, mapped to the same task.
    pub fn held_out_instruction(self) -> anyhow::Result<String> {
        let phrasings = coi_world::Phrasings::builtin()?;
        phrasings
            .of(self.task().event())
            .and_then(|p| p.held_out.first().cloned())
            .with_context(|| format!("{} has no held-out phrasing", self.name()))
    }

    /// The task it presets: its metric, its achievement.
    pub fn task(self) -> Task {
        match self {
            Self::Explore => Task::Explore,
            Self::Sapling => Task::CollectSapling,
            Self::Wood => Task::CollectWood,
            Self::Drink => Task::CollectDrink,
            Self::Stone => Task::CollectStone,
        }
    }

    /// The evaluation rules (peaceful, no survival loss, constant daylight) for this task.
    pub fn rules(self, steps: u32) -> Rules {
        let mut rules = Rules {
            episode_length: steps,
            ..Rules::evaluation()
        };
        match self {
            Self::Explore => {
                let side = explore_world_side(steps);
                rules.world_size = [side, side];
            }
            Self::Stone => {
                rules.start_inventory.insert("wood_pickaxe".into(), 1);
            }
            _ => {}
        }
        rules
    }

    /// Units gained in a recorded episode, by the task's one metric (`Task::units`).
    fn units(self, e: &Episode) -> f64 {
        self.task().units(e.world_views())
    }
}

/// Tiles Crafter shows on either side of the player (its view is 9 tiles wide, 7 high).
pub const VIEW_RADIUS: i64 = 4;

/// Tiles between the farthest a player can get in an episode (one tile a step from the
/// centre, where Crafter spawns it) and the explore world's edge: half the expert's semantic
/// window, so not even that reaches past the edge.
const EXPLORE_MARGIN: u32 = (coi_protocol::payload::SEMANTIC_SIZE / 2) as u32;

/// Side of the explore task's square world for episodes of `steps` steps: no walk of that
/// length reaches its edge (the expert covers ~600 tiles in 1000 steps on some seeds).
pub fn explore_world_side(steps: u32) -> u32 {
    steps.saturating_add(EXPLORE_MARGIN).saturating_mul(2)
}

/// A player tile, as the task metric reads a world.
#[derive(Debug, Clone, Copy)]
struct Tile(i32, i32);

impl WorldView for Tile {
    fn achievement(&self, _: &str) -> u32 {
        0
    }

    fn player(&self) -> (i32, i32) {
        (self.0, self.1)
    }
}

/// The largest straight-line distance from the first of `positions` (one `[x, y]` a row):
/// explore's units.
fn largest_distance(positions: ArrayView2<'_, i32>) -> f64 {
    Task::Explore.units(positions.outer_iter().map(|p| Tile(p[0], p[1])))
}

/// How far one explore episode went, and how near it came to the edge of its world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExploreEpisode {
    /// World seed.
    pub seed: u64,
    /// Largest straight-line distance from spawn, tiles.
    pub largest_distance: f64,
    /// Fewest tiles between the player and the world's edge at any step.
    pub closest_to_edge: i64,
    /// Whether the view ever reached the edge (`closest_to_edge < VIEW_RADIUS`): the edge
    /// caps exploring, so such an episode does not measure it.
    pub touched_edge: bool,
}

impl ExploreEpisode {
    /// Measures the episode of `seed` from its player positions (one `[x, y]` a step) in a
    /// world of `[width, height]` tiles.
    pub fn of(seed: u64, positions: ArrayView2<'_, i32>, world: [u32; 2]) -> Self {
        let (w, h) = (i64::from(world[0]), i64::from(world[1]));
        let closest_to_edge = positions
            .outer_iter()
            .map(|p| {
                let (x, y) = (i64::from(p[0]), i64::from(p[1]));
                x.min(y).min(w - 1 - x).min(h - 1 - y)
            })
            .min()
            .unwrap_or(0);
        Self {
            seed,
            largest_distance: largest_distance(positions),
            closest_to_edge,
            touched_edge: closest_to_edge < VIEW_RADIUS,
        }
    }
}

/// The oracle's goal interval and look-ahead, k: the best mean share of the expert on the
/// training seeds among k ∈ {2, 3, 5, 10} (the PolicyNet learned hindsight gaps from 2 on;
/// `models/weights/policy_net.md`).
pub const ORACLE_EVERY: u64 = 2;

/// The `coi` Imaginator's interval (both goal paths): the best mean share of the expert on the
/// training seeds among k ∈ {10, 6, 4, 2}, with synchronous goals as the evaluation runs them
/// (`training/goal_interval.sh`, `docs/results/goal_interval.md`).
pub const COI_EVERY: u64 = 6;

/// Every other goal producer's interval: a new goal every 10 frames (for memory the best of
/// {10, 6, 4, 2} on the same seeds; the text prior's goal is the same at every k).
pub const EVERY: u64 = 10;

/// A lockstep deadline longer than the policy's wait for a synchronous goal (5 s), so that a
/// frame waits for its action however slow the imagination: Algorithm 2, never a noop.
pub const SYNC_DEADLINE_MS: u64 = 6000;

/// A method: who acts, and who makes its goals.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The scripted expert on privileged state (upper bound).
    Expert,
    /// PolicyNet with the oracle's look-ahead goals (what a perfect Imaginator would give).
    Oracle,
    /// PolicyNet with the `coi` Imaginator's goals (Chain-of-Imagination), through the goal
    /// path `goal_generator.json` chose.
    Coi,
    /// The same with φ(imagination) as the goal (the identity path), whatever the card chose.
    CoiIdentity,
    /// The same with the Goal Generator's goal (the CVAE path), whatever the card chose.
    CoiGoalGenerator,
    /// PolicyNet with the `latent-diffusion` Imaginator's goals (the paper's design).
    LatentDiffusion,
    /// PolicyNet with STEVE-1(text) prior goals.
    TextPrior,
    /// PolicyNet with Multi-Modal Memory goals.
    Memory,
    /// PolicyNet with random goal embeddings.
    Noise,
    /// PolicyNet with no goal at all.
    Unconditional,
    /// Uniformly random actions.
    Random,
}

impl Method {
    /// All methods, in table order. `coi` runs the path the Goal Generator's card chose
    /// (the identity path), so the other path is its ablation row; `coi-identity` stays
    /// selectable.
    pub const ALL: [Method; 10] = [
        Self::Expert,
        Self::Oracle,
        Self::Coi,
        Self::CoiGoalGenerator,
        Self::LatentDiffusion,
        Self::TextPrior,
        Self::Memory,
        Self::Noise,
        Self::Unconditional,
        Self::Random,
    ];

    /// The rows of the `coi` Imaginator: the chosen goal path and each path forced.
    pub const COI_ROWS: [Method; 3] = [Self::Coi, Self::CoiIdentity, Self::CoiGoalGenerator];

    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Expert => "expert",
            Self::Oracle => "policy-net + oracle",
            Self::Coi => "policy-net + coi",
            Self::CoiIdentity => "policy-net + coi, identity goal",
            Self::CoiGoalGenerator => "policy-net + coi, Goal Generator",
            Self::LatentDiffusion => "policy-net + latent-diffusion",
            Self::TextPrior => "policy-net + text-prior",
            Self::Memory => "policy-net + memory",
            Self::Noise => "policy-net + noise",
            Self::Unconditional => "policy-net, no goal",
            Self::Random => "random",
        }
    }

    pub fn slug(self) -> &'static str {
        match self {
            Self::Expert => "expert",
            Self::Oracle => "oracle",
            Self::Coi => "coi",
            Self::CoiIdentity => "coi-identity",
            Self::CoiGoalGenerator => "coi-goal-generator",
            Self::LatentDiffusion => "latent-diffusion",
            Self::TextPrior => "text-prior",
            Self::Memory => "memory",
            Self::Noise => "noise",
            Self::Unconditional => "unconditional",
            Self::Random => "random",
        }
    }

    /// The models its sessions load from the weights folder, by file stem (each with its
    /// `.json` card, which also steers them: the noise σ, the Imaginator's decoding).
    fn weight_files(self) -> &'static [&'static str] {
        match self {
            Self::Expert | Self::Random => &[],
            Self::Oracle | Self::Noise | Self::Unconditional => &["policy_net"],
            Self::TextPrior => &["policy_net", "text_prior"],
            Self::Memory => &["policy_net", "memory"],
            Self::Coi | Self::CoiGoalGenerator => {
                &["policy_net", "tiles", "imaginator", "goal_generator"]
            }
            Self::CoiIdentity => &["policy_net", "tiles", "imaginator"],
            Self::LatentDiffusion => &["policy_net", "tiles", "latent_diffusion"],
        }
    }

    fn producer(self) -> Option<GoalProducer> {
        match self {
            Self::Oracle => Some(GoalProducer::Oracle),
            Self::Coi | Self::CoiIdentity | Self::CoiGoalGenerator => {
                Some(GoalProducer::Imaginator)
            }
            Self::LatentDiffusion => Some(GoalProducer::LatentDiffusion),
            Self::TextPrior => Some(GoalProducer::TextPrior),
            Self::Memory => Some(GoalProducer::Memory),
            Self::Noise => Some(GoalProducer::Noise),
            _ => None,
        }
    }
}

/// Settings of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// Tasks.
    pub tasks: Vec<EvalTask>,
    /// Methods.
    pub methods: Vec<Method>,
    /// Episodes (seeds) per task and method.
    pub seeds: u64,
    /// First seed (inside the evaluation range).
    pub first_seed: u64,
    /// Steps per episode.
    pub steps: u32,
    /// A new goal every k frames.
    pub every: u64,
    /// The oracle's own k (a new look-ahead goal every k frames, k steps ahead), where it is not
    /// `every`; absent in evaluations made before it existed, which used `every`.
    #[serde(default)]
    pub oracle_every: Option<u64>,
    /// The `coi` Imaginator's own k (its rows: `coi`, `coi-identity`, `coi-goal-generator`),
    /// where it is not `every`; absent in evaluations made before it existed, which used `every`.
    #[serde(default)]
    pub coi_every: Option<u64>,
    /// PolicyNet classifier-free guidance scale.
    pub guidance: f64,
    /// DAgger rollouts (`coi dagger`): record the expert's label at every state, on seeds of
    /// the DAgger range instead of the evaluation range.
    #[serde(default)]
    pub labels: bool,
    /// DAgger only: a move onto lava is replaced by the expert's label (the rollout goes on).
    #[serde(default)]
    pub guard_lava: bool,
    /// Give each task's instruction in its first held-out phrasing (never trained on) instead
    /// of its train phrasing (generalization).
    #[serde(default)]
    pub held_out: bool,
    /// Synchronous goals (the paper's Algorithm 2): at every k-th frame the policy waits for
    /// the goal made from that frame, so a goal is 0..k frames old when acted on, whatever
    /// the machine's speed and however many sessions share its cores. Asynchronous (`false`,
    /// what evaluations made before this existed ran): the newest goal, never waiting; in
    /// lockstep the env then runs far faster than real time and outruns a slow imaginator.
    #[serde(default)]
    pub synchronous: bool,
}

impl EvalConfig {
    /// The goal interval of `method`.
    pub fn every_of(&self, method: Method) -> u64 {
        let own = match method {
            Method::Oracle => self.oracle_every,
            m if Method::COI_ROWS.contains(&m) => self.coi_every,
            _ => None,
        };
        own.unwrap_or(self.every)
    }
}

/// Options of one invocation.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Output folder.
    pub out: PathBuf,
    /// What to evaluate.
    pub config: EvalConfig,
    /// Sessions in parallel.
    pub jobs: usize,
    /// Folder of the binaries.
    pub bin_dir: PathBuf,
    /// Who draws the frames (the same frames either way; Crafter's render for timing it).
    pub render: coi_protocol::config::Render,
    /// Folder of the learned weights.
    pub weights_dir: PathBuf,
}

/// The result of one (task, method) pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Task.
    pub task: EvalTask,
    /// Method.
    pub method: Method,
    /// Units per seed, in seed order.
    pub units: Vec<f64>,
    /// Mean units.
    pub mean: f64,
    /// Half-width of the 95% confidence interval of the mean (Student t).
    pub ci95: f64,
    /// Frames per seed whose action missed the lockstep deadline (a noop was applied).
    pub missed_deadlines: Vec<u64>,
    /// Explore only: per seed, how far it went and how near the world's edge.
    pub explore: Vec<ExploreEpisode>,
    /// Explore only: the largest distance from spawn of any seed, tiles.
    pub largest_distance: Option<f64>,
    /// Seconds the session took.
    pub wall_s: f64,
    /// Fingerprint of the learned weights it acted with ([`weights_fingerprint`]); absent for
    /// the expert and random, which use none. A resumed evaluation reruns a cell whose
    /// fingerprint is not the current one.
    #[serde(default)]
    pub weights: Option<String>,
    /// Fingerprint of the process binaries it ran on ([`binaries_fingerprint`]). A resumed
    /// evaluation reruns a cell that ran on other binaries, or on unrecorded ones.
    #[serde(default)]
    pub binaries: Option<String>,
    /// Per seed with goals, the median age of the goal each action followed, in frames from
    /// the frame the goal was made from (absent in cells stored before it was recorded).
    #[serde(default)]
    pub goal_age_p50: Vec<f64>,
}

impl Cell {
    /// Missed deadlines over all seeds.
    pub fn misses(&self) -> u64 {
        self.missed_deadlines.iter().sum()
    }

    /// The median (nearest rank) over seeds of each seed's median goal age, frames; `None`
    /// without goals.
    pub fn goal_age(&self) -> Option<f64> {
        Spread::of(self.goal_age_p50.clone()).map(|s| s.p50)
    }
}

/// CRC-32 over the name and bytes of every weights-folder file the method's sessions load
/// ([`Method::weight_files`]: weights and their `.json`; model cards and golden vectors
/// excluded), in name order: retraining or swapping one of its models changes it, retraining
/// another model does not. `None` for the methods that load no weights.
pub fn weights_fingerprint(method: Method, weights_dir: &Path) -> anyhow::Result<Option<String>> {
    let stems = method.weight_files();
    if stems.is_empty() {
        return Ok(None);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(weights_dir)
        .with_context(|| format!("listing {}", weights_dir.display()))?
        .map(|entry| entry.map(|e| e.path()))
        .collect::<Result<_, _>>()
        .with_context(|| format!("listing {}", weights_dir.display()))?;
    files.retain(|p| {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let stem = name.split('.').next().unwrap_or("");
        p.is_file() && stems.contains(&stem) && !name.ends_with(".md") && !name.contains(".golden.")
    });
    files.sort();
    let mut hasher = crc32fast::Hasher::new();
    for path in &files {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        hasher.update(
            path.file_name()
                .map(|n| n.as_encoded_bytes())
                .unwrap_or(b""),
        );
        hasher.update(&bytes);
    }
    Ok(Some(format!("crc32:{:08x}", hasher.finalize())))
}

/// CRC-32 over the binaries of the processes a session starts: a rebuilt process makes the
/// stored cells and report runs that ran on the old one stale.
pub fn binaries_fingerprint(bin_dir: &Path) -> anyhow::Result<String> {
    let mut hasher = crc32fast::Hasher::new();
    for name in ["env-bridge", "policy-proc", "imaginator-proc"] {
        let path = bin_dir.join(name);
        hasher
            .update(&std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?);
    }
    Ok(format!("crc32:{:08x}", hasher.finalize()))
}

/// The stored cells of `pairs` under `out` that ran with the current weights of their method
/// (`current`) and on the current `binaries`; the others, with why, are to run again.
fn stored_cells(
    out: &Path,
    pairs: &[(EvalTask, Method)],
    current: &[(Method, Option<String>)],
    binaries: &str,
) -> (Vec<Cell>, Vec<String>) {
    let mut done = Vec::new();
    let mut stale = Vec::new();
    for (task, method) in pairs {
        let Ok(cell) = read_json::<Cell>(&cell_dir(out, *task, *method).join("cell.json")) else {
            continue;
        };
        let now = current
            .iter()
            .find(|(m, _)| m == method)
            .and_then(|(_, w)| w.as_ref());
        let why = if cell.weights.as_ref() != now {
            "ran with other weights"
        } else if cell.binaries.as_deref() != Some(binaries) {
            "ran on other process binaries"
        } else {
            done.push(cell);
            continue;
        };
        stale.push(format!("{} / {} {why}", task.name(), method.name()));
    }
    (done, stale)
}

fn cell_dir(out: &Path, task: EvalTask, method: Method) -> PathBuf {
    out.join(format!("{}-{}", task.slug(), method.slug()))
}

pub(crate) fn task_file(
    cfg: &EvalConfig,
    task: EvalTask,
    method: Method,
    weights_dir: &Path,
) -> anyhow::Result<TaskFile> {
    let mut t = TaskFile::with_defaults(format!("eval-{}-{}", task.slug(), method.slug()))?;
    t.seed = cfg.first_seed;
    t.episodes = cfg.seeds;
    t.rules = task.rules(cfg.steps);
    t.policy = match method {
        Method::Expert => PolicySpec {
            kind: PolicyKind::Expert,
            expert: ExpertConfig { survival: true },
            ..PolicySpec::default()
        },
        Method::Random => PolicySpec {
            kind: PolicyKind::Random,
            ..PolicySpec::default()
        },
        _ => PolicySpec {
            kind: PolicyKind::PolicyNet,
            guidance: Some(cfg.guidance),
            ..PolicySpec::default()
        },
    };
    t.imaginator = match method.producer() {
        Some(producer) => ImaginatorSpec {
            enabled: true,
            producer,
            every: cfg.every_of(method),
            goal_generator: match method {
                Method::CoiIdentity => Some(GoalPath::Identity),
                Method::CoiGoalGenerator => Some(GoalPath::Cvae),
                _ => None,
            },
            ..ImaginatorSpec::default()
        },
        None => ImaginatorSpec {
            enabled: false,
            ..ImaginatorSpec::default()
        },
    };
    if cfg.synchronous && t.imaginator.enabled {
        t.policy.sync_every = Some(cfg.every_of(method));
        t.pacing = Pacing::Lockstep {
            deadline_ms: SYNC_DEADLINE_MS,
        };
    }
    // DAgger rollouts without a goal still record the oracle's look-aheads: every state they
    // visit is paired with the goal the oracle would have shown there.
    t.oracle = (method == Method::Oracle || (cfg.labels && method == Method::Unconditional))
        .then_some(OracleConfig {
            every: cfg.every_of(method),
            horizon: cfg.every_of(method),
        });
    t.labels = cfg.labels;
    t.guard_lava = cfg.guard_lava;
    // Labels need the instruction in force from the first frame on, and repeatable runs.
    t.sync_schedule = cfg.labels;
    t.weights_dir = weights_dir.to_path_buf();
    t.instructions = vec![InstructionSpec {
        text: if cfg.held_out {
            task.held_out_instruction()?
        } else {
            task.instruction().into()
        },
        frames: None,
        achievement: None,
        count: None,
        until_success: false,
    }];
    t.strip_every = 25;
    Ok(t)
}

/// Student t quantile (two-sided 95%) for `n − 1` degrees of freedom.
fn t95(n: usize) -> f64 {
    if n < 2 {
        return f64::NAN;
    }
    student_t::quantile(0.975, (n - 1) as f64)
}

/// Mean and 95% CI half-width.
pub fn mean_ci(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, f64::NAN);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t95(n) * (var / n as f64).sqrt())
}

fn run_cell(
    opts: &EvalOptions,
    task: EvalTask,
    method: Method,
    binaries: &str,
    worker: usize,
    counter: &Arc<AtomicU64>,
) -> anyhow::Result<Cell> {
    let started = Instant::now();
    let dir = cell_dir(&opts.out, task, method);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    let report = session::run(&RunOptions {
        task: TaskFile {
            render: opts.render,
            ..task_file(&opts.config, task, method, &opts.weights_dir)?
        },
        out_dir: opts.out.clone(),
        deployment: format!("eval{}w{worker}", std::process::id()),
        bin_dir: opts.bin_dir.clone(),
        progress: false,
        run_dir: Some(dir.clone()),
        frame_counter: Some(counter.clone()),
        log_episodes: false,
    })?;
    if let Some(why) = report.failure {
        bail!(
            "{} / {} failed: {why} (logs in {})",
            task.name(),
            method.name(),
            dir.join("logs").display()
        );
    }
    let mut units = Vec::new();
    let mut missed_deadlines = Vec::new();
    let mut explore = Vec::new();
    for ep_dir in completed_episodes(&dir.join("episodes"))? {
        let e = Episode::load_without_images(&ep_dir)?;
        units.push(task.units(&e));
        missed_deadlines.push(e.action_missed.iter().map(|&m| u64::from(m)).sum());
        if task == EvalTask::Explore {
            let rules: Rules = serde_json::from_value(e.meta.rules.clone())
                .with_context(|| format!("the rules recorded in {}", ep_dir.display()))?;
            explore.push(ExploreEpisode::of(
                e.meta.seed,
                e.player_pos.view(),
                rules.world_size,
            ));
        }
    }
    if units.len() as u64 != opts.config.seeds {
        bail!(
            "{} / {}: {} episodes recorded, {} planned",
            task.name(),
            method.name(),
            units.len(),
            opts.config.seeds
        );
    }
    let at_edge: Vec<String> = explore
        .iter()
        .filter(|x| x.touched_edge)
        .map(|x| {
            format!(
                "seed {} ({:.1} tiles from spawn)",
                x.seed, x.largest_distance
            )
        })
        .collect();
    if !at_edge.is_empty() {
        // The edge stopped them: what was measured is the world's size, not exploring.
        bail!(
            "{} / {}: the player came within {VIEW_RADIUS} tiles of the world's edge in {}; \
             the explore world ({} tiles a side) is too small",
            task.name(),
            method.name(),
            at_edge.join(", "),
            explore_world_side(opts.config.steps)
        );
    }
    let (mean, ci95) = mean_ci(&units);
    let largest_distance =
        (task == EvalTask::Explore).then(|| units.iter().copied().fold(0.0, f64::max));
    let cell = Cell {
        task,
        method,
        units,
        mean,
        ci95,
        missed_deadlines,
        explore,
        largest_distance,
        wall_s: started.elapsed().as_secs_f64(),
        weights: weights_fingerprint(method, &opts.weights_dir)?,
        binaries: Some(binaries.to_owned()),
        goal_age_p50: report
            .episodes
            .iter()
            .filter_map(|e| e.goal_age_frames.as_ref().map(|a| a.p50))
            .collect(),
    };
    write_json(&dir.join("cell.json"), &cell)?;
    Ok(cell)
}

/// The recorded episodes of a cell, one per episode index: a restarted env-bridge reruns the
/// episode it died in into a fresh folder (`….r1`), leaving the cut one behind incomplete, so
/// each index keeps its last complete attempt.
fn completed_episodes(root: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut by_index: BTreeMap<u64, PathBuf> = BTreeMap::new();
    let mut cut = BTreeMap::new();
    for dir in list_episodes(root) {
        let path = dir.join(coi_recording::META_FILE);
        let meta: coi_recording::EpisodeMeta = read_json(&path)?;
        if meta.complete {
            by_index.insert(meta.episode, dir);
        } else {
            cut.insert(meta.episode, dir);
        }
    }
    if let Some((index, dir)) = cut.iter().find(|(i, _)| !by_index.contains_key(i)) {
        bail!(
            "episode {index} has no complete recording ({} was cut short)",
            dir.display()
        );
    }
    Ok(by_index.into_values().collect())
}

/// Runs (or resumes) the evaluation and writes `eval.json`, `eval.md` and `eval.png`.
pub fn eval(opts: &EvalOptions) -> anyhow::Result<Vec<Cell>> {
    let cfg = &opts.config;
    // Evaluation seeds only report; DAgger trains on its own range and never touches them.
    let (range, what) = if cfg.labels {
        (DAGGER_SEEDS, "DAgger")
    } else {
        (EVALUATION_SEEDS, "evaluation")
    };
    if cfg.seeds == 0
        || !range.contains(&cfg.first_seed)
        || !range.contains(&(cfg.first_seed + cfg.seeds - 1))
    {
        bail!("{what} seeds must lie in {range:?}");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let stored = opts.out.join("config.json");
    if stored.exists() {
        let old: EvalConfig = read_json(&stored)?;
        if (
            old.seeds,
            old.first_seed,
            old.steps,
            old.every,
            old.every_of(Method::Oracle),
            old.every_of(Method::Coi),
            old.guidance,
            old.labels,
            old.guard_lava,
            old.held_out,
            old.synchronous,
        ) != (
            cfg.seeds,
            cfg.first_seed,
            cfg.steps,
            cfg.every,
            cfg.every_of(Method::Oracle),
            cfg.every_of(Method::Coi),
            cfg.guidance,
            cfg.labels,
            cfg.guard_lava,
            cfg.held_out,
            cfg.synchronous,
        ) {
            bail!(
                "{} holds an evaluation with other settings; use another --out",
                opts.out.display()
            );
        }
    }
    write_json(&stored, cfg)?;
    let pairs: Vec<(EvalTask, Method)> = cfg
        .tasks
        .iter()
        .flat_map(|t| cfg.methods.iter().map(move |m| (*t, *m)))
        .collect();
    // Read each method's weights once, not once per stored cell.
    let mut current = Vec::new();
    for method in &cfg.methods {
        current.push((*method, weights_fingerprint(*method, &opts.weights_dir)?));
    }
    let binaries = binaries_fingerprint(&opts.bin_dir)?;
    let (done, stale) = stored_cells(&opts.out, &pairs, &current, &binaries);
    for why in stale {
        eprintln!("eval: {why}; running it again");
    }
    let todo: Vec<(EvalTask, Method)> = pairs
        .iter()
        .filter(|(t, m)| !done.iter().any(|c| c.task == *t && c.method == *m))
        .copied()
        .collect();
    let frames_per_cell = cfg.seeds * (u64::from(cfg.steps) + 1);
    let bar = workers::frames_bar("eval", todo.len() as u64 * frames_per_cell);
    let counter = Arc::new(AtomicU64::new(0));
    let ran = workers::run_queue(
        todo,
        opts.jobs,
        |(task, method), worker| run_cell(opts, task, method, &binaries, worker, &counter),
        |cell| {
            let mut line = format!(
                "{} / {}: {:.2} ± {:.2} in {:.0} s",
                cell.task.name(),
                cell.method.name(),
                cell.mean,
                cell.ci95,
                cell.wall_s
            );
            if cell.misses() > 0 {
                line += &format!(", {} missed deadlines", cell.misses());
            }
            if bar.is_hidden() {
                eprintln!("eval: {line}");
            } else {
                bar.println(line);
            }
        },
        || bar.set_position(counter.load(Ordering::Relaxed)),
    );
    bar.finish_and_clear();
    let mut cells = done;
    cells.extend(ran?);
    cells.sort_by_key(|c| (c.task, c.method));
    write_json(&opts.out.join("eval.json"), &cells)?;
    let table = markdown(cfg, &cells);
    std::fs::write(opts.out.join("eval.md"), &table).context("writing eval.md")?;
    chart::chart(&cells, &cfg.tasks, &cfg.methods, &opts.out.join("eval.png"))?;
    Ok(cells)
}

/// The goal intervals of the table's methods that are not `every`, for its header.
fn own_intervals(cfg: &EvalConfig) -> String {
    let oracle = [Method::Oracle];
    let own: Vec<String> = [
        (&oracle[..], "the oracle's"),
        (&Method::COI_ROWS[..], "coi's"),
    ]
    .into_iter()
    .filter(|(rows, _)| rows.iter().any(|m| cfg.methods.contains(m)))
    .filter_map(|(rows, whose)| {
        let k = cfg.every_of(rows[0]);
        (k != cfg.every).then(|| match rows[0] {
            Method::Oracle => format!("{whose}: every {k} frames, {k} steps ahead"),
            _ => format!("{whose}: every {k} frames"),
        })
    })
    .collect();
    if own.is_empty() {
        String::new()
    } else {
        format!(" ({})", own.join("; "))
    }
}

/// The table: one row per method, one column per task, "mean ± ci".
pub fn markdown(cfg: &EvalConfig, cells: &[Cell]) -> String {
    let mut s = format!(
        "Units gained in {} steps (explore: largest distance from spawn, tiles), mean ± 95% CI over {} seeds \
         ({}..{}), evaluation rules; a new goal every {} frames{}, {}, guidance {}.\n\n| method |",
        cfg.steps,
        cfg.seeds,
        cfg.first_seed,
        cfg.first_seed + cfg.seeds,
        cfg.every,
        own_intervals(cfg),
        if cfg.synchronous {
            "each made from the frame it starts at (synchronous: the policy waits for it)"
        } else {
            "asynchronous (the policy acts on the newest goal and never waits for one)"
        },
        cfg.guidance
    );
    for t in &cfg.tasks {
        s += &format!(" {} |", t.name());
    }
    s += "\n|---|";
    s += &"---|".repeat(cfg.tasks.len());
    s += "\n";
    let by: BTreeMap<(EvalTask, Method), &Cell> =
        cells.iter().map(|c| ((c.task, c.method), c)).collect();
    for m in &cfg.methods {
        s += &format!("| {} |", m.name());
        for t in &cfg.tasks {
            match by.get(&(*t, *m)) {
                Some(c) => {
                    let mark = if c.misses() > 0 { MISSED_MARK } else { "" };
                    s += &format!(" {:.2} ± {:.2}{mark} |", c.mean, c.ci95);
                }
                None => s += " – |",
            }
        }
        s += "\n";
    }
    let explored: Vec<String> = cfg
        .methods
        .iter()
        .filter_map(|m| by.get(&(EvalTask::Explore, *m)))
        .filter_map(|c| Some(format!("{} {:.2}", c.method.name(), c.largest_distance?)))
        .collect();
    if !explored.is_empty() {
        let side = explore_world_side(cfg.steps);
        s += &format!(
            "\nExplore, largest distance from spawn of any seed (tiles; a {side}×{side} world, \
             whose edge no episode came within {VIEW_RADIUS} tiles of): {}.\n",
            explored.join(", ")
        );
    }
    let ages: Vec<String> = cfg
        .methods
        .iter()
        .filter_map(|m| {
            let age = cfg
                .tasks
                .iter()
                .filter_map(|t| by.get(&(*t, *m))?.goal_age())
                .reduce(f64::max)?;
            Some(format!("{} {age:.0}", m.name()))
        })
        .collect();
    if !ages.is_empty() {
        s += &format!(
            "\nGoal age when acted on (frames since the goal's source frame; the median seed's \
             median, the largest over the tasks): {}.\n",
            ages.join(", ")
        );
    }
    let missed: Vec<String> = cells
        .iter()
        .filter(|c| c.misses() > 0)
        .map(|c| format!("{} / {}: {}", c.task.name(), c.method.name(), c.misses()))
        .collect();
    if !missed.is_empty() {
        s += &format!(
            "\n{MISSED_MARK} Missed lockstep deadlines (a noop was applied), over all seeds: {}.\n",
            missed.join("; ")
        );
    }
    s
}

/// Marks a cell in which some action missed its lockstep deadline.
const MISSED_MARK: &str = "†";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_interval_of_known_values() {
        let (m, ci) = mean_ci(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert_eq!(m, 5.5);
        // sd = 3.0277, se = 0.9574, t(9) = 2.262
        assert!((ci - 2.1658).abs() < 1e-3, "{ci}");
        assert!(mean_ci(&[3.0]).1.is_nan());
    }

    #[test]
    fn the_interval_uses_the_exact_t_quantile_for_any_n() {
        for (n, want) in [
            (2, 12.706),
            (11, 2.228),
            (13, 2.179),
            (20, 2.093),
            (30, 2.045),
            (101, 1.984),
        ] {
            assert!((t95(n) - want).abs() < 5e-4, "n = {n}: {}", t95(n));
        }
    }

    fn walk(points: &[[i32; 2]]) -> ndarray::Array2<i32> {
        ndarray::Array2::from_shape_vec(
            (points.len(), 2),
            points.iter().flatten().copied().collect(),
        )
        .expect("shape")
    }

    #[test]
    fn an_explore_episode_records_its_reach_and_the_edge() {
        let e = ExploreEpisode::of(
            7,
            walk(&[[50, 50], [53, 54], [50, 47], [96, 50]]).view(),
            [100, 100],
        );
        assert_eq!(e.largest_distance, 46.0);
        assert_eq!(e.closest_to_edge, 3);
        assert!(e.touched_edge, "3 tiles from the edge is inside the view");
        let e = ExploreEpisode::of(7, walk(&[[50, 50], [4, 95]]).view(), [100, 100]);
        assert_eq!(e.closest_to_edge, 4);
        assert!(!e.touched_edge);
    }

    #[test]
    fn no_episode_of_any_length_reaches_the_explore_worlds_edge() {
        for steps in [1, 10, 100, 1000, 4321] {
            let side = explore_world_side(steps);
            let rules = EvalTask::Explore.rules(steps);
            assert_eq!(rules.world_size, [side, side]);
            // Crafter spawns at the centre; a step moves one tile.
            let c = (side / 2) as i32;
            let s = steps as i32;
            let corners = [[c - s, c - s], [c + s, c + s], [c - s, c + s], [c + s, c]];
            for far in corners {
                let e = ExploreEpisode::of(0, walk(&[[c, c], far]).view(), [side, side]);
                assert!(
                    e.closest_to_edge >= i64::from(EXPLORE_MARGIN) - 1 && !e.touched_edge,
                    "{steps} steps, {far:?} in {side}: {e:?}"
                );
            }
        }
    }

    fn episode_folder(root: &Path, name: &str, episode: u64, complete: bool) -> PathBuf {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).expect("dir");
        let meta = coi_recording::EpisodeMeta {
            format: coi_recording::EpisodeMeta::FORMAT,
            episode,
            seed: episode,
            rules: serde_json::Value::Null,
            chunk_steps: 64,
            steps: 0,
            chunks: 0,
            instructions: Default::default(),
            event_names: Vec::new(),
            complete,
            died: false,
        };
        write_json(&dir.join(coi_recording::META_FILE), &meta).expect("meta");
        dir
    }

    #[test]
    fn a_restarted_episode_counts_once_by_its_complete_attempt() {
        let root = tempfile::tempdir().expect("tempdir");
        episode_folder(root.path(), "ep-00000-seed-0", 0, false);
        let retry = episode_folder(root.path(), "ep-00000-seed-0.r1", 0, true);
        let next = episode_folder(root.path(), "ep-00001-seed-1", 1, true);
        assert_eq!(
            completed_episodes(root.path()).expect("episodes"),
            [retry, next]
        );
        episode_folder(root.path(), "ep-00002-seed-2", 2, false);
        let err = completed_episodes(root.path()).expect_err("a cut episode without retry");
        assert!(err.to_string().contains("episode 2"), "{err}");
    }

    /// One seed of 100 steps of the wood task, a goal every 10 frames.
    fn wood_config(methods: Vec<Method>, oracle_every: Option<u64>) -> EvalConfig {
        EvalConfig {
            tasks: vec![EvalTask::Wood],
            methods,
            seeds: 1,
            first_seed: 0,
            steps: 100,
            every: 10,
            oracle_every,
            coi_every: None,
            guidance: 1.0,
            labels: false,
            guard_lava: false,
            held_out: false,
            synchronous: false,
        }
    }

    #[test]
    fn synchronous_evaluation_makes_every_goal_method_wait_and_nothing_else() {
        let methods = vec![Method::Oracle, Method::Coi, Method::Unconditional];
        let cfg = EvalConfig {
            synchronous: true,
            ..wood_config(methods, Some(2))
        };
        let weights = Path::new("models/weights");
        let task = |cfg: &EvalConfig, m| task_file(cfg, EvalTask::Wood, m, weights).expect("task");
        assert_eq!(task(&cfg, Method::Oracle).policy.sync_every, Some(2));
        let coi = task(&cfg, Method::Coi);
        assert_eq!(coi.policy.sync_every, Some(10));
        // The env waits for a late goal instead of applying a noop.
        assert!(
            matches!(coi.pacing, Pacing::Lockstep { deadline_ms } if deadline_ms == SYNC_DEADLINE_MS)
        );
        let no_goal = task(&cfg, Method::Unconditional);
        assert_eq!(no_goal.policy.sync_every, None);
        let asynchronous = EvalConfig {
            synchronous: false,
            ..cfg
        };
        let coi = task(&asynchronous, Method::Coi);
        assert_eq!(coi.policy.sync_every, None);
        assert!(
            !matches!(coi.pacing, Pacing::Lockstep { deadline_ms } if deadline_ms == SYNC_DEADLINE_MS)
        );
    }

    #[test]
    fn only_the_ablation_rows_override_the_chosen_goal_path() {
        let cfg = wood_config(
            vec![Method::Coi, Method::CoiIdentity, Method::CoiGoalGenerator],
            None,
        );
        let weights = Path::new("models/weights");
        let coi = task_file(&cfg, EvalTask::Wood, Method::Coi, weights).expect("task");
        assert_eq!(coi.imaginator.goal_generator, None);
        for (method, path) in [
            (Method::CoiIdentity, GoalPath::Identity),
            (Method::CoiGoalGenerator, GoalPath::Cvae),
        ] {
            let forced = task_file(&cfg, EvalTask::Wood, method, weights).expect("task");
            assert_eq!(forced.imaginator.goal_generator, Some(path));
            assert_eq!(forced.imaginator.producer, coi.imaginator.producer);
        }
    }

    #[test]
    fn the_oracle_and_the_coi_rows_take_their_own_goal_intervals() {
        let methods = vec![
            Method::Oracle,
            Method::Coi,
            Method::CoiIdentity,
            Method::CoiGoalGenerator,
            Method::Memory,
            Method::LatentDiffusion,
        ];
        let cfg = EvalConfig {
            coi_every: Some(6),
            synchronous: true,
            ..wood_config(methods.clone(), Some(2))
        };
        let weights = Path::new("models/weights");
        let task = |cfg: &EvalConfig, m| task_file(cfg, EvalTask::Wood, m, weights).expect("task");
        let oracle = task(&cfg, Method::Oracle);
        assert_eq!(oracle.imaginator.every, 2);
        let look = oracle.oracle.expect("the oracle row publishes look-aheads");
        assert_eq!((look.every, look.horizon), (2, 2));
        for m in [Method::Coi, Method::CoiIdentity, Method::CoiGoalGenerator] {
            let coi = task(&cfg, m);
            assert_eq!(
                (coi.imaginator.every, coi.policy.sync_every),
                (6, Some(6)),
                "{m:?}"
            );
            assert!(coi.oracle.is_none());
        }
        for m in [Method::Memory, Method::LatentDiffusion] {
            assert_eq!(task(&cfg, m).imaginator.every, 10, "{m:?}");
        }
        let header = markdown(&cfg, &[]);
        assert!(
            header.contains("every 10 frames (the oracle's: every 2 frames, 2 steps ahead; coi's: every 6 frames)"),
            "{header}"
        );
        let before = EvalConfig {
            oracle_every: None,
            coi_every: None,
            ..cfg
        };
        for m in methods {
            assert_eq!(task(&before, m).imaginator.every, 10, "{m:?}");
        }
        assert!(markdown(&before, &[]).contains("every 10 frames, each made"));
    }

    fn cell(task: EvalTask, method: Method, misses: u64) -> Cell {
        let units = vec![10.0, 20.0];
        let (mean, ci95) = mean_ci(&units);
        Cell {
            task,
            method,
            explore: Vec::new(),
            largest_distance: (task == EvalTask::Explore).then_some(20.0),
            units,
            mean,
            ci95,
            missed_deadlines: vec![0, misses],
            wall_s: 1.0,
            weights: None,
            binaries: None,
            goal_age_p50: Vec::new(),
        }
    }

    #[test]
    fn a_stored_cell_runs_again_after_its_weights_or_a_process_binary_change() {
        let bins = tempfile::tempdir().expect("tempdir");
        for name in ["env-bridge", "policy-proc", "imaginator-proc"] {
            std::fs::write(bins.path().join(name), name).expect("write");
        }
        let before = binaries_fingerprint(bins.path()).expect("fingerprint");
        let out = tempfile::tempdir().expect("tempdir");
        let store = |task, method, weights: Option<&str>, binaries: Option<&str>| {
            let mut c = cell(task, method, 0);
            (c.weights, c.binaries) = (weights.map(str::to_owned), binaries.map(str::to_owned));
            let dir = cell_dir(out.path(), task, method);
            std::fs::create_dir_all(&dir).expect("mkdir");
            write_json(&dir.join("cell.json"), &c).expect("write");
        };
        store(EvalTask::Wood, Method::Coi, Some("w"), Some(&before));
        store(EvalTask::Wood, Method::Expert, None, Some(&before));
        store(EvalTask::Stone, Method::Coi, Some("old"), Some(&before));
        // A cell stored before cells recorded their binaries.
        store(EvalTask::Stone, Method::Expert, None, None);
        let pairs = [EvalTask::Wood, EvalTask::Stone, EvalTask::Drink]
            .into_iter()
            .flat_map(|t| [(t, Method::Coi), (t, Method::Expert)])
            .collect::<Vec<_>>();
        let current = [(Method::Coi, Some("w".to_owned())), (Method::Expert, None)];
        let kept = |binaries: &str| {
            let (done, stale) = stored_cells(out.path(), &pairs, &current, binaries);
            let done: Vec<_> = done.iter().map(|c| (c.task, c.method)).collect();
            (done, stale)
        };
        let (done, stale) = kept(&before);
        assert_eq!(
            done,
            [
                (EvalTask::Wood, Method::Coi),
                (EvalTask::Wood, Method::Expert)
            ]
        );
        assert_eq!(
            stale,
            [
                "collect stone / policy-net + coi ran with other weights",
                "collect stone / expert ran on other process binaries"
            ]
        );
        std::fs::write(bins.path().join("env-bridge"), "rebuilt").expect("write");
        let after = binaries_fingerprint(bins.path()).expect("fingerprint");
        assert_ne!(after, before);
        let (done, stale) = kept(&after);
        assert!(done.is_empty(), "{done:?} kept across a rebuilt env-bridge");
        assert_eq!(stale.len(), 4);
    }

    #[test]
    fn the_weights_fingerprint_follows_the_models_and_ignores_their_cards() {
        let dir = tempfile::tempdir().expect("tempdir");
        let write = |name: &str, bytes: &[u8]| std::fs::write(dir.path().join(name), bytes);
        write("policy_net.safetensors", b"one").expect("write");
        write("policy_net.md", b"card").expect("write");
        let print = |m| weights_fingerprint(m, dir.path()).expect("fingerprint");
        let first = print(Method::Oracle).expect("a learned method has one");
        assert_eq!(print(Method::Expert), None);
        assert_eq!(print(Method::Random), None);
        write("policy_net.md", b"a longer card").expect("write");
        write("policy_net.golden.safetensors", b"vectors").expect("write");
        assert_eq!(print(Method::Oracle).as_deref(), Some(first.as_str()));
        write("policy_net.safetensors", b"two").expect("write");
        let retrained = print(Method::Oracle).expect("fingerprint");
        assert_ne!(retrained, first);
        write("imaginator.safetensors", b"three").expect("write");
        assert_ne!(print(Method::Coi).expect("fingerprint"), retrained);
        // Retraining the Imaginator or the tokenizer leaves the oracle's cells standing.
        write("tiles.json", b"codes").expect("write");
        assert_eq!(print(Method::Oracle).as_deref(), Some(retrained.as_str()));
        let coi = print(Method::Coi).expect("fingerprint");
        write("tiles.safetensors", b"four").expect("write");
        assert_ne!(print(Method::Coi).expect("fingerprint"), coi);
        assert_eq!(print(Method::Oracle).as_deref(), Some(retrained.as_str()));
        // A card that steers a method is part of its fingerprint.
        let memory = print(Method::Memory).expect("fingerprint");
        write("memory.json", b"k").expect("write");
        assert_ne!(print(Method::Memory).expect("fingerprint"), memory);
    }

    #[test]
    fn the_table_marks_cells_with_missed_deadlines_and_gives_the_reach() {
        let cfg = EvalConfig {
            tasks: vec![EvalTask::Explore, EvalTask::Wood],
            methods: vec![Method::Expert, Method::Random],
            seeds: 2,
            first_seed: 0,
            steps: 1000,
            every: 10,
            oracle_every: None,
            coi_every: None,
            guidance: 2.0,
            labels: false,
            guard_lava: false,
            held_out: false,
            synchronous: false,
        };
        let cells = [
            cell(EvalTask::Explore, Method::Expert, 0),
            cell(EvalTask::Explore, Method::Random, 0),
            cell(EvalTask::Wood, Method::Expert, 0),
            cell(EvalTask::Wood, Method::Random, 3),
        ];
        let md = markdown(&cfg, &cells);
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| random")).collect();
        assert_eq!(
            rows,
            ["| random | 15.00 ± 63.53 | 15.00 ± 63.53† |"],
            "{md}"
        );
        assert!(
            !md.lines()
                .any(|l| l.starts_with("| expert") && l.contains('†')),
            "{md}"
        );
        assert!(
            md.contains(
                "† Missed lockstep deadlines (a noop was applied), over all seeds: \
                 collect wood / random: 3."
            ),
            "{md}"
        );
        assert!(md.contains("a 2064×2064 world"), "{md}");
        assert!(md.contains("expert 20.00, random 20.00"), "{md}");
        let clean = markdown(&cfg, &cells[..3]);
        assert!(!clean.contains('†'), "{clean}");
        assert!(
            md.contains("asynchronous (the policy acts on the newest goal"),
            "{md}"
        );
        assert!(!md.contains("Goal age"), "no cell had goals: {md}");
    }

    #[test]
    fn the_table_gives_each_goal_methods_oldest_task_median_goal_age() {
        let cfg = EvalConfig {
            synchronous: true,
            ..wood_config(vec![Method::Coi, Method::Expert], None)
        };
        let cfg = EvalConfig {
            tasks: vec![EvalTask::Wood, EvalTask::Stone],
            ..cfg
        };
        let mut wood = cell(EvalTask::Wood, Method::Coi, 0);
        wood.goal_age_p50 = vec![9.0, 3.0, 4.0];
        let mut stone = cell(EvalTask::Stone, Method::Coi, 0);
        stone.goal_age_p50 = vec![6.0, 5.0];
        assert_eq!((wood.goal_age(), stone.goal_age()), (Some(4.0), Some(5.0)));
        let md = markdown(
            &cfg,
            &[wood, stone, cell(EvalTask::Wood, Method::Expert, 0)],
        );
        assert!(md.contains("synchronous: the policy waits for it"), "{md}");
        assert!(
            md.contains("the largest over the tasks): policy-net + coi 5."),
            "{md}"
        );
    }
}
