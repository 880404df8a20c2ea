//! `coi drift`, `coi data stats` and `coi data sheet`: index the collected play data, summarise
//! it, and lay random triplets side by side for a person to check.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use coi_dataset::{Dataset, DriftConfig, Split, Variant};
use coi_recording::EVENT_NAMES;
use image::{Rgb, RgbImage};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::Serialize;

use crate::collect::dir_bytes;
use coi_runtime::draw;

/// Builds the index (`coi drift`) and prints what it did.
pub fn drift(root: &Path, cfg: &DriftConfig, jobs: usize) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let data = coi_dataset::DataDir::new(root);
    let report = coi_dataset::index::build(&data, cfg, jobs)
        .with_context(|| format!("indexing {}", root.display()))?;
    for s in &report.skipped {
        eprintln!("drift: skipped {}: {}", s.path.display(), s.reason);
    }
    eprintln!(
        "drift: {} episodes, {} frames in {:.1} s; k in [{}, {}], b = {}",
        report.episodes,
        report.frames,
        started.elapsed().as_secs_f64(),
        cfg.k_min,
        cfg.k_max,
        cfg.backward
    );
    for (variant, n) in &report.triplets {
        eprintln!("drift: {variant:>20}: {n} triplets");
    }
    let d = report.dropped;
    eprintln!(
        "drift: dropped at episode ends: {} backward, {} forward, {} fixed; index in {}",
        d.backward,
        d.forward,
        d.fixed,
        data.index().display()
    );
    Ok(())
}

/// What `coi data stats` prints.
#[derive(Debug, Serialize)]
pub struct Stats {
    /// Episodes per split.
    pub episodes: BTreeMap<String, usize>,
    /// Frames per split.
    pub frames: BTreeMap<String, u64>,
    /// Episodes per rules kind (peaceful / survival_loss / constant_daylight).
    pub rules: BTreeMap<String, usize>,
    /// Episodes that ended in death.
    pub died: usize,
    /// Share of perturbed steps.
    pub perturbed_share: f64,
    /// Actions that missed their deadline.
    pub missed_actions: u64,
    /// Events per kind (all kinds that occur).
    pub events: BTreeMap<String, u64>,
    /// Triplets per variant and split.
    pub triplets: BTreeMap<String, BTreeMap<String, usize>>,
    /// Histogram of k per variant.
    pub k: BTreeMap<String, BTreeMap<u16, usize>>,
    /// Drifts dropped at episode ends.
    pub dropped: coi_dataset::drift::Dropped,
    /// Episodes skipped by `coi drift`.
    pub skipped: usize,
    /// Bytes of recorded episodes.
    pub episode_bytes: u64,
    /// Bytes of the index.
    pub index_bytes: u64,
}

/// Computes the statistics of an indexed dataset.
pub fn stats(root: &Path) -> anyhow::Result<Stats> {
    let ds = Dataset::open(root).with_context(|| format!("opening {}", root.display()))?;
    let mut episodes = BTreeMap::new();
    let mut frames = BTreeMap::new();
    let mut rules = BTreeMap::new();
    let (mut perturbed, mut steps, mut missed) = (0u64, 0u64, 0u64);
    for e in &ds.episodes {
        *episodes.entry(e.split.name().to_string()).or_insert(0) += 1;
        *frames.entry(e.split.name().to_string()).or_insert(0) += u64::from(e.steps);
        *rules.entry(rules_kind(&e.rules)).or_insert(0) += 1;
        perturbed += u64::from(e.perturbed);
        steps += u64::from(e.steps.saturating_sub(1));
        missed += u64::from(e.missed);
    }
    let mut events = BTreeMap::new();
    for (&kind, &amount) in ds.events.kind.iter().zip(&ds.events.amount) {
        let name = EVENT_NAMES
            .get(kind as usize)
            .map_or("unknown", String::as_str);
        *events.entry(name.to_string()).or_insert(0) += u64::from(amount);
    }
    let mut triplets = BTreeMap::new();
    let mut k = BTreeMap::new();
    for v in Variant::ALL {
        let per_split: BTreeMap<String, usize> = Split::ALL
            .iter()
            .map(|s| (s.name().to_string(), ds.triplets(v, *s).len()))
            .collect();
        triplets.insert(v.name().to_string(), per_split);
        let mut hist = BTreeMap::new();
        for t in ds.triplets.iter().filter(|t| t.is_in(v)) {
            *hist.entry(t.k).or_insert(0) += 1;
        }
        k.insert(v.name().to_string(), hist);
    }
    Ok(Stats {
        episodes,
        frames,
        rules,
        died: ds.episodes.iter().filter(|e| e.died).count(),
        perturbed_share: perturbed as f64 / steps.max(1) as f64,
        missed_actions: missed,
        events,
        triplets,
        k,
        dropped: ds.report.dropped,
        skipped: ds.report.skipped.len(),
        episode_bytes: dir_bytes(&ds.dir.blocks()),
        index_bytes: dir_bytes(&ds.dir.index()),
    })
}

fn rules_kind(rules: &serde_json::Value) -> String {
    let flag = |name: &str| rules[name].as_bool().unwrap_or(false);
    format!(
        "{}{}{}",
        if flag("peaceful") {
            "peaceful"
        } else {
            "hostile"
        },
        if flag("survival_loss") {
            ", survival loss"
        } else {
            ", no survival loss"
        },
        if flag("constant_daylight") {
            ", daylight"
        } else {
            ", day/night"
        }
    )
}

/// Prints `stats` for a person.
pub fn print_stats(s: &Stats) {
    let total_frames: u64 = s.frames.values().sum();
    let total_episodes: usize = s.episodes.values().sum();
    println!("frames   {total_frames} in {total_episodes} episodes");
    for (split, n) in &s.episodes {
        println!(
            "  {split:<11} {n:>6} episodes {:>9} frames",
            s.frames[split]
        );
    }
    println!("rules");
    for (kind, n) in &s.rules {
        println!("  {kind:<45} {n:>6} episodes");
    }
    println!(
        "died {} episodes; perturbed {:.1}% of steps; {} missed actions",
        s.died,
        100.0 * s.perturbed_share,
        s.missed_actions
    );
    println!("events (units gained, all splits)");
    for (name, n) in &s.events {
        println!("  {name:<22} {n:>9}");
    }
    println!("triplets           train validation   test");
    for (variant, per) in &s.triplets {
        println!(
            "  {variant:<20} {:>7} {:>7} {:>7}",
            per["train"], per["validation"], per["test"]
        );
    }
    println!("k distribution");
    for (variant, hist) in &s.k {
        let cells: Vec<String> = hist.iter().map(|(k, n)| format!("{k}:{n}")).collect();
        println!("  {variant:<20} {}", cells.join(" "));
    }
    let d = s.dropped;
    println!(
        "dropped at episode ends: {} backward, {} forward, {} fixed; {} episodes skipped",
        d.backward, d.forward, d.fixed, s.skipped
    );
    println!(
        "disk     {:.1} MB episodes, {:.1} MB index",
        s.episode_bytes as f64 / 1e6,
        s.index_bytes as f64 / 1e6
    );
}

/// Options of `coi data sheet`.
#[derive(Debug, Clone)]
pub struct SheetOptions {
    /// Dataset root.
    pub root: PathBuf,
    /// Triplets to show.
    pub count: usize,
    /// Which variant.
    pub variant: Variant,
    /// Which split.
    pub split: Split,
    /// Seed of the draw.
    pub seed: u64,
    /// Output PNG (default: `<root>/sheets/<variant>-<split>-seed<seed>.png`).
    pub out: Option<PathBuf>,
}

const SCALE: u32 = 2;
const TILE: u32 = 64 * SCALE;
const GAP: u32 = 4;
const LABEL: u32 = 22;
const PER_ROW: u32 = 4;
const CELL_W: u32 = 2 * TILE + GAP + 3 * GAP;
const CELL_H: u32 = TILE + LABEL + 2 * GAP;

/// Writes a contact sheet of random triplets: observation | sub-goal, labelled with the
/// instruction (a train phrasing of the event), k and the drift direction. Returns its path.
pub fn sheet(opts: &SheetOptions) -> anyhow::Result<PathBuf> {
    let ds =
        Dataset::open(&opts.root).with_context(|| format!("opening {}", opts.root.display()))?;
    let mut rng = SmallRng::seed_from_u64(opts.seed);
    let mut picked = ds.triplets(opts.variant, opts.split);
    anyhow::ensure!(
        !picked.is_empty(),
        "no {} triplets in the {} split",
        opts.variant.name(),
        opts.split.name()
    );
    picked.shuffle(&mut rng);
    picked.truncate(opts.count);
    let rows = (picked.len() as u32).div_ceil(PER_ROW);
    let mut img = RgbImage::from_pixel(PER_ROW * CELL_W, rows * CELL_H, Rgb([24, 24, 24]));
    let mut by_episode: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, t) in picked.iter().enumerate() {
        by_episode.entry(t.episode).or_default().push(i);
    }
    for (episode, cells) in by_episode {
        let ep = ds.load_episode(episode)?;
        for i in cells {
            let t = picked[i];
            let (x, y) = (
                (i as u32 % PER_ROW) * CELL_W + GAP,
                (i as u32 / PER_ROW) * CELL_H + GAP,
            );
            blit(&mut img, &ep.frame, t.obs as usize, x, y);
            blit(&mut img, &ep.frame, t.goal as usize, x + TILE + GAP, y);
            let phrasings = ds.phrasings(t.event, false);
            let text = phrasings
                .get(rng.random_range(0..phrasings.len().max(1)))
                .cloned()
                .unwrap_or_else(|| EVENT_NAMES[t.event as usize].clone());
            let drift = match t.drift {
                0 => "fixed".to_string(),
                1 => "forward".to_string(),
                d => format!("backward {}", -d),
            };
            let max = ((CELL_W - 2 * GAP) / 8) as usize;
            draw::text(&mut img, x, y + TILE + 3, &text, Rgb([255, 255, 255]), max);
            let info = format!("k={} {drift} t={}", t.k, t.obs);
            draw::text(&mut img, x, y + TILE + 13, &info, Rgb([170, 200, 255]), max);
        }
    }
    let out = opts.out.clone().unwrap_or_else(|| {
        opts.root.join("sheets").join(format!(
            "{}-{}-seed{}.png",
            opts.variant.name(),
            opts.split.name(),
            opts.seed
        ))
    });
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    img.save(&out)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(out)
}

fn blit(img: &mut RgbImage, frames: &ndarray::Array4<u8>, t: usize, x0: u32, y0: u32) {
    for y in 0..TILE {
        for x in 0..TILE {
            let (fy, fx) = ((y / SCALE) as usize, (x / SCALE) as usize);
            let px = [0, 1, 2].map(|c| frames[[t, fy, fx, c]]);
            img.put_pixel(x0 + x, y0 + y, Rgb(px));
        }
    }
}
