//! Adaptive refresh measured on outcomes: the `coi` imaginator imagining again once the policy
//! has reached the goal in force (φ distance) or once it is stale, against a new goal every k
//! frames, and against fixed k at the imagination count adaptive refresh made. Real time at 30
//! frames/s, where an imagination (tens of ms) leaves the second core idle most of each k, so
//! when to imagine is a choice; in lockstep the imaginator is busy back to back anyway.

use std::fmt::Write as _;

use coi_protocol::config::AdaptiveRefresh;
use coi_runtime::results::EpisodeResult;
use coi_world::Pacing;

use super::cells::{self, Planned, Ran};
use super::{ReportOptions, mean_ci_text, task_config};
use crate::eval::{self, EvalConfig, EvalTask, Method};

/// The adaptive setting, fixed before any run (not tuned on evaluation seeds):
/// `tasks/adaptive-refresh.toml` runs it on training seeds.
pub const ADAPTIVE: AdaptiveRefresh = AdaptiveRefresh {
    reach: 0.5,
    stale: 2 * eval::EVERY,
};

const FPS: f64 = 30.0;

/// How a run refreshes its goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refresh {
    Fixed(u64),
    Adaptive,
}

impl Refresh {
    fn name(self) -> String {
        match self {
            Refresh::Fixed(k) => format!("fixed-{k}"),
            Refresh::Adaptive => "adaptive".into(),
        }
    }

    fn label(self) -> String {
        match self {
            Refresh::Fixed(k) => format!("every {k} frames"),
            Refresh::Adaptive => format!(
                "adaptive: reached (≤ {} of the start distance in φ) or {} frames old",
                ADAPTIVE.reach, ADAPTIVE.stale
            ),
        }
    }
}

fn plan(opts: &ReportOptions, refresh: Refresh) -> anyhow::Result<Vec<Planned>> {
    let p = opts.profile;
    let cfg = EvalConfig {
        seeds: p.async_seeds,
        steps: p.async_steps,
        // Real time: the deployment's asynchronous goals.
        synchronous: false,
        // Fixed against adaptive around `eval::EVERY`, the setting fixed before any run.
        coi_every: None,
        ..task_config(opts, false, &[Method::Coi])
    };
    EvalTask::ALL
        .iter()
        .map(|&t| {
            let mut task = eval::task_file(&cfg, t, Method::Coi, &opts.weights_dir)?;
            task.pacing = Pacing::RealTime { fps: FPS };
            task.record = false;
            match refresh {
                // Beyond the card's longest horizon `every` only spaces the imaginations out:
                // the imaginator still imagines that horizon ahead.
                Refresh::Fixed(k) => task.imaginator.every = k,
                Refresh::Adaptive => task.imaginator.adaptive = Some(ADAPTIVE),
            }
            Ok(Planned {
                name: run_name(t, refresh),
                task,
                method: Method::Coi,
            })
        })
        .collect()
}

fn run_name(task: EvalTask, refresh: Refresh) -> String {
    format!("{}-{}", task.slug(), refresh.name())
}

fn units(e: &[EpisodeResult]) -> Vec<f64> {
    e.iter()
        .map(|x| x.segments.iter().map(|g| g.units).sum())
        .collect()
}

/// Frames per imagination over every episode of `ran`.
fn interval(ran: &[&Ran]) -> f64 {
    let (frames, goals) = ran
        .iter()
        .flat_map(|r| &r.episodes)
        .fold((0u64, 0u64), |(f, g), e| (f + e.steps, g + e.goals));
    frames as f64 / goals.max(1) as f64
}

/// Runs the part (first fixed k and adaptive, then fixed k at adaptive's measured count) and
/// returns its table and the sessions' time.
pub(super) fn refresh(opts: &ReportOptions) -> anyhow::Result<(String, f64)> {
    let base = Refresh::Fixed(eval::EVERY);
    let mut planned = plan(opts, base)?;
    planned.extend(plan(opts, Refresh::Adaptive)?);
    let mut ran = cells::run_part(opts, "refresh", planned, opts.jobs)?;
    let adaptive = EvalTask::ALL
        .iter()
        .map(|t| cells::named(&ran, &run_name(*t, Refresh::Adaptive)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let matched = Refresh::Fixed(interval(&adaptive).round() as u64);
    ran.extend(cells::run_part(
        opts,
        "refresh",
        plan(opts, matched)?,
        opts.jobs,
    )?);
    let p = opts.profile;
    let mut s = format!(
        "\n## Adaptive refresh\n\n`coi` imaginator at {FPS} frames/s, {} seeds × {} steps per task. Fixed: a new goal every k frames. Adaptive (`imaginator.adaptive`, set before any run): imagine again once ‖φ(newest frame) − goal‖ is at most {} of ‖φ(source frame) − goal‖, or once the goal is {} frames past its source frame; adaptive runs imagine {} frames ahead, fixed ones min(k, {}) frames (the card's longest horizon). The third row of each task refreshes every k frames at the count adaptive refresh made (its frames per imagination over all tasks, rounded: k = {}; no third row when that is the first row's k).\n\n| task | refresh | frames per imagination | units |\n|---|---|---|---|\n",
        p.async_seeds,
        p.async_steps,
        ADAPTIVE.reach,
        ADAPTIVE.stale,
        eval::EVERY,
        eval::EVERY,
        match matched {
            Refresh::Fixed(k) => k,
            Refresh::Adaptive => 0,
        },
    );
    for t in EvalTask::ALL {
        // At adaptive's count a fixed k may be the base k itself: one row for it.
        let rows = [base, Refresh::Adaptive, matched];
        for refresh in rows.into_iter().take(if matched == base { 2 } else { 3 }) {
            let r = cells::named(&ran, &run_name(t, refresh))?;
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} | {} |",
                t.slug(),
                refresh.label(),
                interval(&[r]),
                mean_ci_text(&units(&r.episodes)),
            );
        }
    }
    let wall_s = ran.iter().map(|r| r.wall_s).sum();
    Ok((s, wall_s))
}
