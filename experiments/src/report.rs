//! `coi report`: the paper's evaluation on Crafter and what it never measured, in one command
//! that resumes. Every part runs through the real runtime on evaluation seeds only (the same
//! seeds for every method) and writes its table into `report.md`; the figures go beside it.
//!
//! Parts: the programmatic tasks (every method), prompt chains, held-out phrasings, asynchrony
//! on outcomes (asynchronous against synchronous imagination, slowed imaginations, real-time
//! pacing), imaginator kills during chains, and one GIF and strip per method.

mod cells;
pub mod chains;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use coi_dataset::EVALUATION_SEEDS;
use coi_protocol::config::DEFAULT_GUIDANCE;
use coi_runtime::results::EpisodeResult;
use coi_runtime::task::{Fault, TaskFile};
use coi_world::{Pacing, Rules};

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
    };
}

/// One invocation.
#[derive(Debug, Clone)]
pub struct ReportOptions {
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

/// Imagination made this many times slower in the asynchrony part.
const SLOWDOWNS: [f64; 3] = [1.0, 2.0, 5.0];

/// Runs (or resumes) every part and writes `<out>/report.md`; returns its text.
pub fn report(opts: &ReportOptions) -> anyhow::Result<String> {
    let started = Instant::now();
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

    let chained = run_chains(opts, "chains", &CHAIN_METHODS, None)?;
    md += &chain_tables(&chained, &CHAIN_METHODS, p.chain_seeds);

    let (text, asynchrony_s) = asynchrony(opts)?;
    md += &text;
    let (text, faults_s) = faults(opts, &chained)?;
    md += &text;
    let (text, showcase_s) = showcase(opts, &figures)?;
    md += &text;
    md += NOT_YET;
    let sessions_s = tasks.iter().chain(&held_out).map(|c| c.wall_s).sum::<f64>()
        + chained.values().map(|r| r.wall_s).sum::<f64>()
        + asynchrony_s
        + faults_s
        + showcase_s;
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

/// What the report does not measure yet, said where a reader looks for it.
const NOT_YET: &str = "
## Not measured yet

- Goal Drift variants (goal_drift, backward_only, forward_only, backward_once_fixed) as the `coi` imaginator's training data, and conditioning without the learned goal queries: each needs the imaginator retrained on its variant (`coi train imaginator`), not yet run.
- A family held out entirely (the imaginator and the text prior retrained without any phrasing or event of one family).
- Adaptive refresh (imagine again when the sub-goal is reached or stale, against fixed k at equal imagination count).
";

fn task_config(opts: &ReportOptions, held_out: bool, methods: &[Method]) -> EvalConfig {
    EvalConfig {
        tasks: EvalTask::ALL.to_vec(),
        methods: methods.to_vec(),
        seeds: opts.profile.task_seeds,
        first_seed: EVALUATION_SEEDS.start,
        steps: opts.profile.task_steps,
        every: eval::EVERY,
        oracle_every: Some(eval::ORACLE_EVERY),
        guidance: DEFAULT_GUIDANCE,
        labels: false,
        guard_lava: false,
        held_out,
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
            "imagination → φ, as the goal (the path the Goal Generator's card chose)",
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
fn chain_task(
    opts: &ReportOptions,
    chain: Chain,
    method: Method,
    seeds: u64,
) -> anyhow::Result<TaskFile> {
    let cfg = EvalConfig {
        seeds,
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

/// Every chain × method (with `faults` added to each, if any), resumably.
fn run_chains(
    opts: &ReportOptions,
    part: &str,
    methods: &[Method],
    faults: Option<u64>,
) -> anyhow::Result<BTreeMap<(&'static str, Method), Ran>> {
    let seeds = opts.profile.chain_seeds;
    let mut planned = Vec::new();
    let mut keys = Vec::new();
    for chain in CHAINS {
        if faults.is_some() && chain.steps.len() < 4 {
            continue;
        }
        for &method in methods {
            let mut task = chain_task(opts, chain, method, seeds)?;
            if let Some(every) = faults {
                task.faults = kills(seeds, chain.episode_length(), every);
            }
            let name = format!("{}-{}", chain.name, method.slug());
            keys.push(((chain.name, method), name.clone()));
            planned.push(Planned { name, task, method });
        }
    }
    let ran = cells::run_all(
        part,
        &opts.out.join(part),
        planned,
        opts.jobs,
        &opts.bin_dir,
        &opts.weights_dir,
    )?;
    let mut by_key = BTreeMap::new();
    for (key, name) in keys {
        let r = ran
            .iter()
            .find(|r| r.name == name)
            .with_context(|| format!("{name} did not run"))?;
        by_key.insert(key, r.clone());
    }
    Ok(by_key)
}

/// imaginator-proc SIGKILLed every `every` frames of every episode.
fn kills(episodes: u64, steps: u32, every: u64) -> Vec<Fault> {
    (0..episodes)
        .flat_map(|episode| {
            (1..)
                .map(move |i| i * every)
                .take_while(move |s| *s < u64::from(steps))
                .map(move |step| Fault {
                    process: "imaginator-proc".into(),
                    episode,
                    step,
                })
        })
        .collect()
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
        "\n## Prompt chaining\n\nEach instruction gives way to the next once its achievement rose by its count, or after {} frames; success rate of each step and of the whole chain, %, over {seeds} seeds. The instruction switches in the running deployment, as `coi instruct` would switch it.\n",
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
        s += " whole chain |\n|---|";
        s += &"---|".repeat(chain.steps.len() + 1);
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
            let _ = writeln!(s, " {} |", rate_text(&whole));
        }
    }
    s
}

fn spread_mean(episodes: &[EpisodeResult], pick: impl Fn(&EpisodeResult) -> Option<f64>) -> f64 {
    let values: Vec<f64> = episodes.iter().filter_map(pick).collect();
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// Asynchronous against synchronous imagination (Algorithm 2) at equal k, in lockstep and at 30
/// frames/s, with the imagination as costly as measured and slowed ×2 and ×5.
fn asynchrony(opts: &ReportOptions) -> anyhow::Result<(String, f64)> {
    let p = opts.profile;
    let pacings = [
        ("lockstep", Pacing::default()),
        ("real time, 30 frames/s", Pacing::RealTime { fps: 30.0 }),
    ];
    let mut planned = Vec::new();
    let mut rows = Vec::new();
    for (pi, (pacing_name, pacing)) in pacings.iter().enumerate() {
        for slowdown in SLOWDOWNS {
            for sync in [false, true] {
                let cfg = EvalConfig {
                    seeds: p.async_seeds,
                    steps: p.async_steps,
                    ..task_config(opts, false, &[Method::Coi])
                };
                let mut task =
                    eval::task_file(&cfg, EvalTask::Wood, Method::Coi, &opts.weights_dir)?;
                task.pacing = *pacing;
                task.imaginator.slowdown = slowdown;
                task.policy.sync_every = sync.then_some(cfg.every);
                task.record = false;
                let mode = if sync { "synchronous" } else { "asynchronous" };
                let name = format!("p{pi}-x{slowdown}-{mode}");
                rows.push((name.clone(), *pacing_name, slowdown, mode));
                planned.push(Planned {
                    name,
                    task,
                    method: Method::Coi,
                });
            }
        }
    }
    let ran = cells::run_all(
        "asynchrony",
        &opts.out.join("asynchrony"),
        planned,
        opts.jobs,
        &opts.bin_dir,
        &opts.weights_dir,
    )?;
    let mut s = format!(
        "\n## Asynchrony measured on outcomes\n\n`coi` imaginator, \"{}\", a new goal every {} frames, {} seeds × {} steps. Asynchronous: the policy acts on the newest goal and never waits; synchronous (the paper's Algorithm 2): at every {}th frame the policy waits for the goal imagined from it. Slowdown: `imaginator.slowdown` (each imagination sleeps (k − 1) × its own cost after it). Goal latency: from the source frame's render to the goal's arrival. Goal age: frames from a goal's source frame to each action that followed it. Decide: policy-proc's time from a frame to its action, waiting included.\n\n| pacing | imagination | mode | units | frames/s | goal latency p50, ms | goal age p50 / p99, frames | decide, ms per frame | missed actions |\n|---|---|---|---|---|---|---|---|---|\n",
        EvalTask::Wood.instruction(),
        eval::EVERY,
        p.async_seeds,
        p.async_steps,
        eval::EVERY
    );
    for (name, pacing, slowdown, mode) in rows {
        let r = ran
            .iter()
            .find(|r| r.name == name)
            .with_context(|| format!("{name} did not run"))?;
        let e = &r.episodes;
        let units: Vec<f64> = e
            .iter()
            .map(|x| x.segments.iter().map(|g| g.units).sum())
            .collect();
        let cost = if slowdown > 1.0 {
            format!("×{slowdown}")
        } else {
            "as measured".into()
        };
        let _ = writeln!(
            s,
            "| {pacing} | {cost} | {mode} | {} | {:.0} | {:.1} | {:.0} / {:.0} | {:.2} | {} |",
            mean_ci_text(&units),
            spread_mean(e, |x| Some(x.env_fps)),
            spread_mean(e, |x| x.goal_latency_ms.map(|g| g.p50)),
            spread_mean(e, |x| x.goal_age_frames.map(|g| g.p50)),
            spread_mean(e, |x| x.goal_age_frames.map(|g| g.p99)),
            spread_mean(e, |x| Some(x.decide_ms)),
            e.iter().map(|x| x.missed_actions).sum::<u64>(),
        );
    }
    Ok((s, ran.iter().map(|r| r.wall_s).sum()))
}

/// The imaginator SIGKILLed every `kill_every` frames during the longest chain, against the
/// same chain without faults.
fn faults(
    opts: &ReportOptions,
    clean: &BTreeMap<(&str, Method), Ran>,
) -> anyhow::Result<(String, f64)> {
    let every = opts.profile.kill_every;
    let killed = run_chains(opts, "faults", &[Method::Coi], Some(every))?;
    let mut s = format!(
        "\n## Faults measured on outcomes\n\nThe `coi` imaginator SIGKILLed at every {every}th frame of the four-step chain at which it runs (a kill due while it is still restarting waits for it, so the restarts column counts the kills), against the same chain without faults; the supervisor restarts it, and the policy keeps its last goal meanwhile.\n\n| run | whole chain, % | units (all steps) | imaginator restarts | frames lost | missed actions | actions without a goal after the first |\n|---|---|---|---|---|---|---|\n"
    );
    let chain = CHAINS[3];
    for (what, runs) in [("no faults", clean), ("imaginator killed", &killed)] {
        let Some(r) = runs.get(&(chain.name, Method::Coi)) else {
            continue;
        };
        let e = &r.episodes;
        let (_, whole) = chain_rates(chain, e);
        let units: Vec<f64> = e
            .iter()
            .map(|x| x.segments.iter().map(|g| g.units).sum())
            .collect();
        let lost: u64 = e
            .iter()
            .map(|x| u64::from(chain.episode_length()).saturating_sub(x.steps))
            .sum();
        let _ = writeln!(
            s,
            "| {what} | {} | {} | {} | {lost} | {} | {} |",
            rate_text(&whole),
            mean_ci_text(&units),
            e.iter().map(|x| x.restarts.len()).sum::<usize>(),
            e.iter().map(|x| x.missed_actions).sum::<u64>(),
            e.iter()
                .map(|x| x.actions_that_lost_their_goal)
                .sum::<u64>(),
        );
    }
    Ok((s, killed.values().map(|r| r.wall_s).sum()))
}

/// One episode of the four-step chain per method, as a GIF (frame | imagination in force) and a
/// strip.
fn showcase(opts: &ReportOptions, figures: &Path) -> anyhow::Result<(String, f64)> {
    let chain = CHAINS[3];
    let mut planned = Vec::new();
    for method in CHAIN_METHODS {
        let mut task = chain_task(opts, chain, method, 1)?;
        task.gif_every = Some(GIF_EVERY);
        task.strip_every = STRIP_EVERY;
        planned.push(Planned {
            name: method.slug().into(),
            task,
            method,
        });
    }
    let dir = opts.out.join("showcase");
    let ran = cells::run_all(
        "showcase",
        &dir,
        planned,
        opts.jobs,
        &opts.bin_dir,
        &opts.weights_dir,
    )?;
    let mut s = format!(
        "\n## One episode per method\n\nThe four-step chain on seed {}: each GIF shows the frame and the imagination in force (every {GIF_EVERY}th frame); each strip column the frame an imagination was made from, the imagination, and the real frame k steps later (frames alone for the methods without imagination).\n\n| method | episode | strip |\n|---|---|---|\n",
        EVALUATION_SEEDS.start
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kills_fall_every_n_frames_of_every_episode_and_never_past_its_end() {
        let faults = kills(2, 350, 100);
        let at: Vec<(u64, u64)> = faults.iter().map(|f| (f.episode, f.step)).collect();
        assert_eq!(
            at,
            [(0, 100), (0, 200), (0, 300), (1, 100), (1, 200), (1, 300)]
        );
        assert!(faults.iter().all(|f| f.process == "imaginator-proc"));
    }
}
