//! `coi collect`: expert play recorded through the runtime, in blocks of episodes run one
//! session per core, deterministic from one master seed and resumable.
//!
//! A *block* is `block_episodes` consecutive episodes under one rules kind, run by one
//! `coi run` session (env-bridge + policy-proc, no imaginator) with `sync_schedule`, so the
//! block repeats exactly for its seeds. A block is complete once its `done.json` exists; an
//! interrupted collection resumes by deleting and rerunning incomplete blocks.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use coi_dataset::index::{SplitsFile, read_json, write_json};
use coi_dataset::seeds::{collection_seed, mix, split_of};
use coi_dataset::{DataDir, EVALUATION_SEEDS, SplitShares};
use coi_recording::{Episode, list_episodes};
use coi_world::{Pacing, Rules};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::workers;
use coi_runtime::session::{self, RunOptions};
use coi_runtime::task::{
    ExpertConfig, ImaginatorSpec, PolicyKind, PolicySpec, RandomSchedule, TaskFile,
};

/// What to collect. The defaults are the documented dataset (`docs/data.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollectConfig {
    /// Everything below that is random follows from this seed.
    pub master_seed: u64,
    /// At least this many frames.
    pub frames: u64,
    /// At least this many distinct world seeds (one episode each).
    pub min_seeds: u64,
    /// Steps per episode (an episode records steps + 1 frames unless the player dies).
    pub episode_length: u32,
    /// Episodes per block (one session).
    pub block_episodes: u64,
    /// Share of steps replaced by perturbation bursts.
    pub perturb: f64,
    /// Frames before an unfinished instruction gives way to the next.
    pub instruction_timeout: u64,
    /// Lockstep deadline per action; generous, since a missed action would break the
    /// repeatability of a block.
    pub deadline_ms: u64,
    /// Split shares by world seed.
    pub splits: SplitShares,
    /// The rules kinds and their shares of blocks.
    pub rules_mix: Vec<RulesShare>,
}

/// One kind of rules in the mix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RulesShare {
    /// Name of the kind.
    pub name: String,
    /// Relative weight.
    pub weight: f64,
    /// The rules (episode_length is set from the collection's).
    pub rules: Rules,
}

impl Default for CollectConfig {
    fn default() -> Self {
        let stock = Rules::default();
        Self {
            master_seed: 0,
            frames: 500_000,
            min_seeds: 1000,
            episode_length: 500,
            block_episodes: 20,
            perturb: 0.1,
            instruction_timeout: 60,
            deadline_ms: 2000,
            splits: SplitShares::default(),
            rules_mix: vec![
                RulesShare {
                    name: "evaluation".into(),
                    weight: 0.5,
                    rules: Rules::evaluation(),
                },
                RulesShare {
                    name: "crafter".into(),
                    weight: 0.3,
                    rules: stock.clone(),
                },
                RulesShare {
                    name: "peaceful_survival".into(),
                    weight: 0.2,
                    rules: Rules {
                        peaceful: true,
                        ..stock
                    },
                },
            ],
        }
    }
}

/// One block of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Block {
    /// Block index.
    pub index: usize,
    /// Global index of its first episode.
    pub first_episode: u64,
    /// World seed of its first episode (the others follow consecutively).
    pub first_seed: u64,
    /// Name of its rules kind.
    pub rules: String,
}

/// What a finished block wrote (`done.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockDone {
    /// The block.
    pub block: Block,
    /// Frames recorded.
    pub frames: u64,
    /// Episodes recorded.
    pub episodes: u64,
    /// Episodes that ended in death.
    pub died: u64,
    /// Actions that missed their deadline (0 keeps the block repeatable).
    pub missed_actions: u64,
    /// Process restarts during the block.
    pub restarts: u32,
    /// Seconds it took.
    pub wall_s: f64,
}

/// The collection's summary, printed and written as `collection-summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CollectSummary {
    /// Frames in the dataset.
    pub frames: u64,
    /// Episodes (= distinct world seeds).
    pub episodes: u64,
    /// Blocks.
    pub blocks: usize,
    /// Blocks run by this invocation (the rest were done before).
    pub blocks_run: usize,
    /// Wall time of this invocation.
    pub wall_s: f64,
    /// Frames per second of this invocation.
    pub frames_per_s: f64,
    /// Bytes on disk of the episodes.
    pub disk_bytes: u64,
    /// Episodes per rules kind.
    pub episodes_per_rules: BTreeMap<String, u64>,
    /// Episodes that ended in death.
    pub died: u64,
}

/// Options of one invocation.
#[derive(Debug, Clone)]
pub struct CollectOptions {
    /// Dataset root.
    pub out: PathBuf,
    /// The plan parameters.
    pub config: CollectConfig,
    /// Sessions in parallel.
    pub jobs: usize,
    /// Folder of the coi binaries.
    pub bin_dir: PathBuf,
}

/// Runs (or resumes) a collection.
pub fn collect(opts: &CollectOptions) -> anyhow::Result<CollectSummary> {
    let started = Instant::now();
    let cfg = &opts.config;
    validate(cfg)?;
    let data = DataDir::new(&opts.out);
    std::fs::create_dir_all(data.blocks())
        .with_context(|| format!("creating {}", data.blocks().display()))?;
    if data.collection().exists() {
        let stored: CollectConfig = read_json(&data.collection())?;
        if &stored != cfg {
            bail!(
                "{} holds a collection with another configuration; resume it with the same \
                 settings, or collect into a new folder",
                data.collection().display()
            );
        }
    } else {
        write_json(&data.collection(), cfg)?;
    }
    let mut blocks = plan(cfg, initial_blocks(cfg));
    let mut ran = Vec::new();
    loop {
        let done_frames: u64 = blocks
            .iter()
            .filter_map(|b| read_done(&data, b.index))
            .map(|d| d.frames)
            .sum();
        let todo: Vec<Block> = blocks
            .iter()
            .filter(|b| read_done(&data, b.index).is_none())
            .cloned()
            .collect();
        ran.extend(todo.iter().map(|b| b.index));
        run_blocks(opts, &data, &todo, &blocks, done_frames)?;
        let frames: u64 = blocks
            .iter()
            .filter_map(|b| read_done(&data, b.index))
            .map(|d| d.frames)
            .sum();
        if frames >= cfg.frames {
            break;
        }
        // Deaths cut episodes short: add blocks (the plan only grows, deterministically).
        let per_block = cfg.block_episodes * (u64::from(cfg.episode_length) + 1);
        let more = (cfg.frames - frames).div_ceil(per_block) as usize;
        blocks = plan(cfg, blocks.len() + more);
    }
    let splits = write_splits(&data, cfg, &blocks)?;
    let mut episodes_per_rules = BTreeMap::new();
    let mut summary = CollectSummary {
        frames: 0,
        episodes: 0,
        blocks: blocks.len(),
        blocks_run: ran.len(),
        wall_s: started.elapsed().as_secs_f64(),
        frames_per_s: 0.0,
        disk_bytes: dir_bytes(&data.blocks()),
        episodes_per_rules: BTreeMap::new(),
        died: 0,
    };
    let mut frames_run = 0;
    for b in &blocks {
        let done = read_done(&data, b.index).context("a block lost its done.json")?;
        summary.frames += done.frames;
        summary.episodes += done.episodes;
        summary.died += done.died;
        *episodes_per_rules.entry(b.rules.clone()).or_insert(0) += done.episodes;
        if ran.contains(&b.index) {
            frames_run += done.frames;
        }
    }
    summary.episodes_per_rules = episodes_per_rules;
    summary.frames_per_s = frames_run as f64 / summary.wall_s.max(1e-9);
    debug_assert_eq!(
        splits.seeds.values().map(Vec::len).sum::<usize>() as u64,
        summary.episodes
    );
    write_json(&data.root.join("collection-summary.json"), &summary)?;
    Ok(summary)
}

fn validate(cfg: &CollectConfig) -> anyhow::Result<()> {
    if cfg.block_episodes == 0 || cfg.episode_length == 0 {
        bail!("block_episodes and episode_length must be at least 1");
    }
    if cfg.rules_mix.is_empty() || cfg.rules_mix.iter().any(|r| r.weight < 0.0) {
        bail!("rules_mix needs at least one kind and no negative weight");
    }
    if !(0.0..1.0).contains(&cfg.perturb) {
        bail!("perturb must be in [0, 1)");
    }
    Ok(())
}

fn initial_blocks(cfg: &CollectConfig) -> usize {
    let per_episode = u64::from(cfg.episode_length) + 1;
    let episodes = cfg.min_seeds.max(cfg.frames.div_ceil(per_episode)).max(1);
    episodes.div_ceil(cfg.block_episodes) as usize
}

/// The first `n` blocks of the plan: each block's rules kind is drawn from the master seed.
pub fn plan(cfg: &CollectConfig, n: usize) -> Vec<Block> {
    let total: f64 = cfg.rules_mix.iter().map(|r| r.weight).sum();
    (0..n)
        .map(|index| {
            let mut rng = SmallRng::seed_from_u64(mix(cfg.master_seed, index as u64));
            let mut u = rng.random::<f64>() * total;
            let mut kind = &cfg.rules_mix[cfg.rules_mix.len() - 1];
            for r in &cfg.rules_mix {
                if u < r.weight {
                    kind = r;
                    break;
                }
                u -= r.weight;
            }
            let first_episode = index as u64 * cfg.block_episodes;
            Block {
                index,
                first_episode,
                first_seed: collection_seed(cfg.master_seed, first_episode),
                rules: kind.name.clone(),
            }
        })
        .collect()
}

/// The task file of a block.
fn block_task(cfg: &CollectConfig, block: &Block) -> anyhow::Result<TaskFile> {
    let kind = cfg
        .rules_mix
        .iter()
        .find(|r| r.name == block.rules)
        .context("a block names a rules kind the mix does not have")?;
    let rules = Rules {
        episode_length: cfg.episode_length,
        ..kind.rules.clone()
    };
    let mut task = TaskFile::with_defaults(format!("block-{:05}", block.index))?;
    task.seed = block.first_seed;
    task.episodes = cfg.block_episodes;
    task.rules = rules;
    task.pacing = Pacing::Lockstep {
        deadline_ms: cfg.deadline_ms,
    };
    task.policy = PolicySpec {
        kind: PolicyKind::Expert,
        expert: ExpertConfig { survival: true },
        perturb: cfg.perturb,
        ..PolicySpec::default()
    };
    task.imaginator = ImaginatorSpec {
        enabled: false,
        ..ImaginatorSpec::default()
    };
    task.random_schedule = Some(RandomSchedule {
        timeout: cfg.instruction_timeout,
        seed: mix(cfg.master_seed ^ 0x5ced, block.index as u64),
        ..RandomSchedule::default()
    });
    task.sync_schedule = true;
    task.strip_every = 1_000_000;
    Ok(task)
}

fn read_done(data: &DataDir, index: usize) -> Option<BlockDone> {
    read_json(&data.block_done(index)).ok()
}

fn run_blocks(
    opts: &CollectOptions,
    data: &DataDir,
    todo: &[Block],
    all: &[Block],
    done_frames: u64,
) -> anyhow::Result<()> {
    if todo.is_empty() {
        return Ok(());
    }
    let cfg = &opts.config;
    let planned = all.len() as u64 * cfg.block_episodes * (u64::from(cfg.episode_length) + 1);
    let counter = Arc::new(AtomicU64::new(0));
    let bar = workers::frames_bar("collect", planned);
    bar.set_position(done_frames);
    bar.reset_eta();
    let finished = AtomicU64::new(0);
    let started = Instant::now();
    let result = workers::run_queue(
        todo.to_vec(),
        opts.jobs,
        |block, worker| run_block(opts, data, &block, worker, &counter),
        |done| {
            let n = finished.fetch_add(1, Ordering::Relaxed) + 1;
            if bar.is_hidden() {
                // No terminal (CI, a log file): one line per block.
                let frames = counter.load(Ordering::Relaxed);
                let rate = frames as f64 / started.elapsed().as_secs_f64();
                let left = planned.saturating_sub(done_frames + frames);
                eprintln!(
                    "collect: {} | {n}/{} blocks, {rate:.0} frames/s, ETA {:.0} s",
                    describe(done),
                    todo.len(),
                    left as f64 / rate.max(1e-9)
                );
            } else {
                bar.set_message(format!("{n}/{} blocks", todo.len()));
            }
        },
        || bar.set_position(done_frames + counter.load(Ordering::Relaxed)),
    );
    bar.finish_and_clear();
    result.map(drop)
}

fn describe(done: &BlockDone) -> String {
    let b = &done.block;
    format!(
        "block {} ({}, seeds {}..{}): {} frames in {:.0} s, {} died, {} missed actions",
        b.index,
        b.rules,
        b.first_seed,
        b.first_seed + done.episodes,
        done.frames,
        done.wall_s,
        done.died,
        done.missed_actions
    )
}

fn run_block(
    opts: &CollectOptions,
    data: &DataDir,
    block: &Block,
    worker: usize,
    counter: &Arc<AtomicU64>,
) -> anyhow::Result<BlockDone> {
    let started = Instant::now();
    let dir = data.block(block.index);
    if dir.exists() {
        // An interrupted earlier attempt: the block is rerun whole (it repeats exactly).
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    let task = block_task(&opts.config, block)?;
    let report = session::run(&RunOptions {
        task,
        out_dir: data.blocks(),
        deployment: format!("collect{}w{worker}", std::process::id()),
        bin_dir: opts.bin_dir.clone(),
        progress: false,
        run_dir: Some(dir.clone()),
        frame_counter: Some(counter.clone()),
        log_episodes: false,
    })
    .with_context(|| format!("block {}", block.index))?;
    if let Some(why) = report.failure {
        bail!(
            "block {} failed: {why} (logs in {})",
            block.index,
            dir.join("logs").display()
        );
    }
    let mut done = BlockDone {
        block: block.clone(),
        frames: 0,
        episodes: 0,
        died: 0,
        missed_actions: 0,
        restarts: report.restarts.iter().map(|(_, n)| n).sum(),
        wall_s: started.elapsed().as_secs_f64(),
    };
    for ep_dir in list_episodes(&dir.join("episodes")) {
        let ep = Episode::load_without_images(&ep_dir)
            .with_context(|| format!("checking block {}", block.index))?;
        if !ep.meta.complete {
            bail!("{}: episode not complete", ep_dir.display());
        }
        done.frames += ep.len() as u64;
        done.episodes += 1;
        done.died += u64::from(ep.meta.died);
        done.missed_actions += ep.action_missed.iter().map(|&m| u64::from(m)).sum::<u64>();
    }
    if done.episodes != opts.config.block_episodes {
        bail!(
            "block {}: {} episodes recorded, {} planned",
            block.index,
            done.episodes,
            opts.config.block_episodes
        );
    }
    write_json(&data.block_done(block.index), &done)?;
    Ok(done)
}

fn write_splits(
    data: &DataDir,
    cfg: &CollectConfig,
    blocks: &[Block],
) -> anyhow::Result<SplitsFile> {
    let mut seeds: BTreeMap<_, Vec<u64>> = BTreeMap::new();
    for b in blocks {
        for s in b.first_seed..b.first_seed + cfg.block_episodes {
            if EVALUATION_SEEDS.contains(&s) {
                bail!("seed {s} lies in the evaluation range");
            }
            seeds
                .entry(split_of(cfg.master_seed, s, cfg.splits))
                .or_default()
                .push(s);
        }
    }
    let file = SplitsFile {
        master_seed: cfg.master_seed,
        seeds,
        evaluation_seeds: [EVALUATION_SEEDS.start, EVALUATION_SEEDS.end],
    };
    write_json(&data.splits(), &file)?;
    Ok(file)
}

/// Total size of the files under `dir`.
pub fn dir_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            match entry.metadata() {
                Ok(m) if m.is_dir() => stack.push(entry.path()),
                Ok(m) => total += m.len(),
                Err(_) => {}
            }
        }
    }
    total
}
