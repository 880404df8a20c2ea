//! `coi report`: the paper's evaluation on Crafter and what it never measured, in one command
//! that resumes. Every part runs through the real runtime on evaluation seeds only (the same
//! seeds for every method) and writes its table into `report.md`; the figures go beside it.
//!
//! Parts: the programmatic tasks (every method), prompt chains, held-out phrasings, asynchrony
//! on outcomes (asynchronous against synchronous imagination, slowed imaginations, real-time
//! pacing), imaginator kills during chains, adaptive refresh against fixed k, one GIF and
//! strip per method, and the ablations that retrain models (`training/ablations.sh`).

mod ablations;
mod age_chart;
mod asynchrony;
mod cells;
pub mod chains;
mod faults;
mod refresh;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use coi_dataset::EVALUATION_SEEDS;
use coi_protocol::config::DEFAULT_GUIDANCE;
use coi_runtime::results::EpisodeResult;
use coi_runtime::task::TaskFile;
use coi_world::Rules;

use crate::eval::{self, EvalConfig, EvalOptions, EvalTask, Method, mean_ci};
use cells::{Planned, Ran};
use chains::{CHAINS, Chain};

/// How many seeds and steps each part takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Profile {
    /// Its name in the report.
    pub name: &'static str,
    /// Seeds per task and method (programmatic tasks, held-out phrasings).
    pub task_seeds: u64,
    /// Steps per programmatic episode.
    pub task_steps: u32,
    /// Seeds per chain and method.
    pub chain_seeds: u64,
    /// Seeds per asynchrony setting.
    pub async_seeds: u64,
    /// Steps per asynchrony episode.
    pub async_steps: u32,
    /// The imaginator is SIGKILLed every this many frames in the fault part.
    pub kill_every: u64,
    /// Training steps of each ablation's imaginator.
    pub ablation_steps: u32,
    /// Seeds per task of each ablation's closed-loop runs.
    pub ablation_seeds: u64,
}

impl Profile {
    /// The report as the issue asks for it (hours on 2 cores; it resumes).
    pub const FULL: Profile = Profile {
        name: "full",
        task_seeds: 20,
        task_steps: 1000,
        chain_seeds: 50,
        async_seeds: 20,
        async_steps: 500,
        kill_every: 100,
        ablation_steps: 800,
        ablation_seeds: 20,
    };
    /// The same parts with few seeds and short episodes, in CI-sized time.
    pub const QUICK: Profile = Profile {
        name: "quick",
        task_seeds: 2,
        task_steps: 500,
        chain_seeds: 3,
        async_seeds: 2,
        async_steps: 300,
        kill_every: 100,
        ablation_steps: 20,
        ablation_seeds: 2,
    };
}

/// A part of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// The programmatic tasks (every method, the goal ablation) and held-out phrasings.
    Tasks,
    /// Prompt chains.
    Chains,
    /// Asynchronous against synchronous imagination, slowed, lockstep and real time.
    Asynchrony,
    /// Imaginator kills during chains.
    Faults,
    /// Adaptive refresh against fixed k.
    Refresh,
    /// One GIF and strip per method.
    Showcase,
    /// The ablations that retrain models: Goal Drift variants, learned goal queries, a family
    /// held out (`training/ablations.sh`; installs PyTorch into `.venv` when it is missing).
    Ablations,
}

/// One invocation.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Only these parts (empty: all). A partial report is written to `--out`, never published.
    pub only: Vec<Part>,
    /// Where the runs and the report go (resumed from what is there).
    pub out: PathBuf,
    /// Seeds and steps.
    pub profile: Profile,
    /// Sessions in parallel.
    pub jobs: usize,
    /// Folder of the binaries.
    pub bin_dir: PathBuf,
    /// Folder of the learned weights.
    pub weights_dir: PathBuf,
    /// Also copy the report and its figures here (`docs/results`).
    pub publish: Option<PathBuf>,
}

/// The methods of the chains, the faults' comparison and the showcase: every goal producer the
/// PolicyNet follows, with the expert above and no goal below.
const CHAIN_METHODS: [Method; 8] = [
    Method::Expert,
    Method::Oracle,
    Method::Coi,
    Method::LatentDiffusion,
    Method::TextPrior,
    Method::Memory,
    Method::Noise,
    Method::Unconditional,
];

/// The methods that read the instruction's text.
const TEXT_METHODS: [Method; 4] = [
    Method::Coi,
    Method::LatentDiffusion,
    Method::TextPrior,
    Method::Memory,
];

/// Runs (or resumes) every part and writes `<out>/report.md`; returns its text.
pub fn report(opts: &ReportOptions) -> anyhow::Result<String> {
    let started = Instant::now();
    // Stored runs compare their task files, which name the weights folder: one spelling of it.
    let weights_dir = std::path::absolute(&opts.weights_dir)
        .with_context(|| format!("resolving {}", opts.weights_dir.display()))?;
    let opts = &ReportOptions {
        weights_dir,
        ..opts.clone()
    };
    let p = opts.profile;
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let figures = opts.out.join("figures");
    std::fs::create_dir_all(&figures).with_context(|| format!("creating {}", figures.display()))?;
    let mut md = format!(
        "# coi report ({} profile)\n\nEvery run goes through the real processes, on evaluation seeds only ({}..), the same seeds for every method; mean ± 95% CI (Student t). Regenerate with `coi report{}`.\n",
        p.name,
        EVALUATION_SEEDS.start,
        if p.name == "quick" { " --quick" } else { "" }
    );

    anyhow::ensure!(
        opts.only.is_empty() || opts.publish.is_none(),
        "a report of some parts only is not published (--no-publish)"
    );
    let runs = |part: Part| opts.only.is_empty() || opts.only.contains(&part);
    let mut sessions_s = 0.0;
    if runs(Part::Tasks) {
        let tasks = programmatic(opts, &opts.out.join("tasks"), false, &Method::ALL)?;
        std::fs::copy(opts.out.join("tasks/eval.png"), figures.join("tasks.png"))
            .context("copying the tasks chart")?;
        md += &format!(
            "\n## Programmatic tasks\n\n{}\n![units per task and method](figures/tasks.png)\n",
            eval::markdown(&task_config(opts, false, &Method::ALL), &tasks)
        );
        md += &goal_ablation(&tasks);
        let held_out = programmatic(opts, &opts.out.join("held-out"), true, &TEXT_METHODS)?;
        md += &generalization(&tasks, &held_out);
        sessions_s += tasks.iter().chain(&held_out).map(|c| c.wall_s).sum::<f64>();
    }
    if runs(Part::Chains) {
        let chained = run_chains(opts, "chains", &CHAIN_METHODS)?;
        md += &chain_tables(&chained, &CHAIN_METHODS, p.chain_seeds);
        sessions_s += chained.values().map(|r| r.wall_s).sum::<f64>();
    }
    let parts: [(Part, PartFn); 5] = [
        (Part::Asynchrony, asynchrony::asynchrony),
        (Part::Faults, |opts, _| faults::faults(opts)),
        (Part::Refresh, |opts, _| refresh::refresh(opts)),
        (Part::Showcase, showcase),
        (Part::Ablations, ablations::ablations),
    ];
    for (part, run) in parts {
        if runs(part) {
            let (text, s) = run(opts, &figures)?;
            md += &text;
            sessions_s += s;
        }
    }
    let _ = writeln!(
        md,
        "\nTime: the report's sessions took {:.1} min together, {} at a time on {} cores (this invocation: {:.1} min of wall time; a part kept from an earlier invocation costs it nothing).",
        sessions_s / 60.0,
        opts.jobs,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        started.elapsed().as_secs_f64() / 60.0
    );
    std::fs::write(opts.out.join("report.md"), &md).context("writing report.md")?;
    if let Some(docs) = &opts.publish {
        publish(&opts.out, &md, docs, p)?;
    }
    Ok(md)
}

/// A part that runs its sessions and returns its text and their time.
type PartFn = fn(&ReportOptions, &Path) -> anyhow::Result<(String, f64)>;

fn task_config(opts: &ReportOptions, held_out: bool, methods: &[Method]) -> EvalConfig {
    EvalConfig {
        tasks: EvalTask::ALL.to_vec(),
        methods: methods.to_vec(),
        seeds: opts.profile.task_seeds,
        first_seed: EVALUATION_SEEDS.start,
        steps: opts.profile.task_steps,
        every: eval::EVERY,
        oracle_every: Some(eval::ORACLE_EVERY),
        coi_every: Some(eval::COI_EVERY),
        guidance: DEFAULT_GUIDANCE,
        labels: false,
        guard_lava: false,
        held_out,
        synchronous: true,
    }
}

fn programmatic(
    opts: &ReportOptions,
    out: &Path,
    held_out: bool,
    methods: &[Method],
) -> anyhow::Result<Vec<eval::Cell>> {
    eval::eval(&EvalOptions {
        out: out.to_path_buf(),
        config: task_config(opts, held_out, methods),
        jobs: opts.jobs,
        bin_dir: opts.bin_dir.clone(),
        render: coi_protocol::config::Render::Rust,
        weights_dir: opts.weights_dir.clone(),
    })
}

fn cell_of(cells: &[eval::Cell], task: EvalTask, method: Method) -> Option<&eval::Cell> {
    cells.iter().find(|c| c.task == task && c.method == method)
}

fn mean_ci_text(values: &[f64]) -> String {
    let (mean, ci) = mean_ci(values);
    format!("{mean:.2} ± {ci:.2}")
}

/// A success rate in % (values of 0 or 100), mean ± 95% CI.
fn rate_text(values: &[f64]) -> String {
    let (mean, ci) = mean_ci(values);
    format!("{mean:.0} ± {ci:.0}")
}

/// The paper's Table 3 rows that need no retraining: the imagination as the goal or through the
/// Goal Generator, and noise goals, each against text-only goals.
fn goal_ablation(tasks: &[eval::Cell]) -> String {
    let rows = [
        (
            Method::Coi,
            "imagination → the goal path `goal_generator.json` chose (the `coi` row)",
        ),
        (
            Method::CoiGoalGenerator,
            "imagination → Goal Generator (CVAE) → goal",
        ),
        (Method::TextPrior, "no imagination: text-only goal prior"),
        (Method::Noise, "random-noise goals"),
    ];
    let mut s = String::from(
        "\n### Ablation: how the goal is made (units, programmatic tasks)\n\n| goal |",
    );
    for t in EvalTask::ALL {
        let _ = write!(s, " {} |", t.name());
    }
    s += "\n|---|";
    s += &"---|".repeat(EvalTask::ALL.len());
    for (method, what) in rows {
        let _ = write!(s, "\n| {what} |");
        for t in EvalTask::ALL {
            match cell_of(tasks, t, method) {
                Some(c) => {
                    let _ = write!(s, " {:.2} ± {:.2} |", c.mean, c.ci95);
                }
                None => s += " – |",
            }
        }
    }
    s + "\n"
}

/// Held-out phrasings against train phrasings, per method that reads text.
fn generalization(train: &[eval::Cell], held_out: &[eval::Cell]) -> String {
    let mut s = String::from(
        "\n## Generalization: held-out phrasings (never trained on)\n\nEach task's instruction in its first held-out phrasing against its train phrasing, same seeds. Kept: held-out mean / train mean.\n\n| method | task | train phrasing | held-out phrasing | kept |\n|---|---|---|---|---|\n",
    );
    for method in TEXT_METHODS {
        for t in EvalTask::ALL {
            let (Some(a), Some(b)) = (cell_of(train, t, method), cell_of(held_out, t, method))
            else {
                continue;
            };
            let kept = if a.mean.abs() > 1e-9 {
                format!("{:.0}%", 100.0 * b.mean / a.mean)
            } else {
                "–".into()
            };
            let held = t.held_out_instruction().unwrap_or_default();
            let _ = writeln!(
                s,
                "| {} | {} (\"{}\" / \"{held}\") | {:.2} ± {:.2} | {:.2} ± {:.2} | {kept} |",
                method.name(),
                t.name(),
                t.instruction(),
                a.mean,
                a.ci95,
                b.mean,
                b.ci95
            );
        }
    }
    s
}

/// A chain's task for `method`: the method's settings from `coi eval`, the chain's schedule.
/// `synchronous`: lockstep parts wait for each goal (as `coi eval` does); real-time parts
/// run the deployment's asynchronous goals, where a waiting policy would miss frames.
fn chain_task(
    opts: &ReportOptions,
    chain: Chain,
    method: Method,
    seeds: u64,
    synchronous: bool,
) -> anyhow::Result<TaskFile> {
    let cfg = EvalConfig {
        seeds,
        synchronous,
        ..task_config(opts, false, &[method])
    };
    let mut task = eval::task_file(&cfg, EvalTask::Wood, method, &opts.weights_dir)?;
    task.name = format!("chain-{}-{}", chain.name, method.slug());
    task.rules = Rules {
        episode_length: chain.episode_length(),
        ..Rules::evaluation()
    };
    task.instructions = chain.instructions();
    task.record = false;
    Ok(task)
}

/// Every chain × method, resumably.
fn run_chains(
    opts: &ReportOptions,
    part: &str,
    methods: &[Method],
) -> anyhow::Result<BTreeMap<(&'static str, Method), Ran>> {
    let seeds = opts.profile.chain_seeds;
    let mut planned = Vec::new();
    let mut keys = Vec::new();
    for chain in CHAINS {
        for &method in methods {
            let task = chain_task(opts, chain, method, seeds, true)?;
            let name = format!("{}-{}", chain.name, method.slug());
            keys.push(((chain.name, method), name.clone()));
            planned.push(Planned { name, task, method });
        }
    }
    let ran = cells::run_part(opts, part, planned, opts.jobs)?;
    let mut by_key = BTreeMap::new();
    for (key, name) in keys {
        let r = cells::named(&ran, &name)?;
        by_key.insert(key, r.clone());
    }
    Ok(by_key)
}

/// Per-step and whole-chain success rates (%, mean ± 95% CI over the seeds).
fn chain_rates(chain: Chain, episodes: &[EpisodeResult]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let scores: Vec<Vec<bool>> = episodes.iter().map(|e| chain.score(e)).collect();
    let per_step = (0..chain.steps.len())
        .map(|i| {
            scores
                .iter()
                .map(|s| if s[i] { 100.0 } else { 0.0 })
                .collect()
        })
        .collect();
    let whole = scores
        .iter()
        .map(|s| if s.iter().all(|&ok| ok) { 100.0 } else { 0.0 })
        .collect();
    (per_step, whole)
}

fn chain_tables(ran: &BTreeMap<(&str, Method), Ran>, methods: &[Method], seeds: u64) -> String {
    let mut s = format!(
        "\n## Prompt chaining\n\nEach instruction gives way to the next once its achievement rose by its count, or after {} frames; success rate of each step and of the whole chain, %, over {seeds} seeds, and the frames the finished chains took from the first instruction to the last step's success (mean ± 95% CI, how many finished). The instruction switches in the running deployment, as `coi instruct` would switch it.\n",
        chains::BUDGET
    );
    for chain in CHAINS {
        let _ = write!(s, "\n### {}\n\n| method |", chain.name);
        for step in chain.steps {
            let count = if step.count > 1 {
                format!(" ×{}", step.count)
            } else {
                String::new()
            };
            let _ = write!(s, " \"{}\"{count} |", step.text);
        }
        s += " whole chain | frames to finish (finished) |\n|---|";
        s += &"---|".repeat(chain.steps.len() + 2);
        s += "\n";
        for &method in methods {
            let Some(r) = ran.get(&(chain.name, method)) else {
                continue;
            };
            let (steps, whole) = chain_rates(chain, &r.episodes);
            let _ = write!(s, "| {} |", method.name());
            for step in steps {
                let _ = write!(s, " {} |", rate_text(&step));
            }
            let frames: Vec<f64> = r
                .episodes
                .iter()
                .filter_map(|e| chain.frames_to_finish(e))
                .map(|f| f as f64)
                .collect();
            let (mean, ci) = mean_ci(&frames);
            let finish = match frames.len() {
                0 => "– (0)".to_string(),
                1 => format!("{mean:.0} (1)"),
                n => format!("{mean:.0} ± {ci:.0} ({n})"),
            };
            let _ = writeln!(s, " {} | {finish} |", rate_text(&whole));
        }
    }
    s
}

/// One episode of the longest chain per method, as a GIF (frame | imagination in force) and a
/// strip.
fn showcase(opts: &ReportOptions, figures: &Path) -> anyhow::Result<(String, f64)> {
    let chain = chains::longest();
    let mut planned = Vec::new();
    for method in CHAIN_METHODS {
        let mut task = chain_task(opts, chain, method, 1, true)?;
        task.gif_every = Some(GIF_EVERY);
        task.strip_every = STRIP_EVERY;
        planned.push(Planned {
            name: method.slug().into(),
            task,
            method,
        });
    }
    let dir = opts.out.join("showcase");
    let ran = cells::run_part(opts, "showcase", planned, opts.jobs)?;
    let mut s = format!(
        "\n## One episode per method\n\nThe {} chain on seed {}: each GIF shows the frame and the imagination in force (every {GIF_EVERY}th frame); each strip column the frame an imagination was made from, the imagination, and the real frame k steps later (frames alone for the methods without imagination).\n\n| method | episode | strip |\n|---|---|---|\n",
        chain.name, EVALUATION_SEEDS.start
    );
    for method in CHAIN_METHODS {
        let results = dir.join(method.slug()).join("results");
        for ext in ["gif", "png"] {
            let to = figures.join(format!("{}.{ext}", method.slug()));
            std::fs::copy(results.join(format!("episode-00000.{ext}")), &to)
                .with_context(|| format!("copying the {ext} of {}", method.slug()))?;
        }
        let _ = writeln!(
            s,
            "| {} | ![](figures/{slug}.gif) | ![](figures/{slug}.png) |",
            method.name(),
            slug = method.slug()
        );
    }
    Ok((s, ran.iter().map(|r| r.wall_s).sum()))
}

/// Frames between the GIF's pictures, and between the strip's columns (small enough files to
/// keep in docs/).
const GIF_EVERY: u64 = 16;
const STRIP_EVERY: u64 = 50;

/// Copies `report.md` and its figures into `docs`, as `report.md` (full) or `report-quick.md`.
fn publish(out: &Path, md: &str, docs: &Path, profile: Profile) -> anyhow::Result<()> {
    let stem = if profile.name == "full" {
        "report".to_string()
    } else {
        format!("report-{}", profile.name)
    };
    let figures = docs.join(&stem);
    std::fs::create_dir_all(&figures).with_context(|| format!("creating {}", figures.display()))?;
    for entry in std::fs::read_dir(out.join("figures"))? {
        let path = entry?.path();
        if let Some(name) = path.file_name() {
            std::fs::copy(&path, figures.join(name))
                .with_context(|| format!("copying {}", path.display()))?;
        }
    }
    let text = md.replace("(figures/", &format!("({stem}/"));
    std::fs::write(docs.join(format!("{stem}.md")), text)
        .context("writing the published report")?;
    Ok(())
}
