//! Asynchrony measured on outcomes: the `coi` imaginator asynchronous (the policy acts on the
//! newest goal and never waits) against synchronous (the paper's Algorithm 2: at every k-th
//! frame the policy waits for the goal imagined from it) at equal k, in lockstep and at 30
//! frames/s, with the imagination as costly as measured and slowed ×2 and ×5.

use std::fmt::Write as _;

use std::path::Path;

use coi_runtime::results::{EpisodeResult, GOAL_AGE_BINS};
use coi_world::Pacing;

use super::age_chart::{self, Curve};
use super::cells::{self, Planned};
use super::{ReportOptions, mean_ci_text, task_config};
use crate::eval::{self, EvalConfig, EvalTask, Method, SYNC_DEADLINE_MS};

/// Imagination made this many times slower (`imaginator.slowdown`).
const SLOWDOWNS: [f64; 3] = [1.0, 2.0, 5.0];

/// Runs the part one session at a time (rates and latencies measured with no other session
/// on the cores) and returns its table and the sessions' time.
pub(super) fn asynchrony(opts: &ReportOptions, figures: &Path) -> anyhow::Result<(String, f64)> {
    let p = opts.profile;
    let pacings = [
        (
            "lockstep",
            Pacing::Lockstep {
                deadline_ms: SYNC_DEADLINE_MS,
            },
        ),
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
                    synchronous: sync,
                    // This part's design: `coi` at k = `eval::EVERY`, as its table says.
                    coi_every: None,
                    ..task_config(opts, false, &[Method::Coi])
                };
                let mut task =
                    eval::task_file(&cfg, EvalTask::Wood, Method::Coi, &opts.weights_dir)?;
                task.pacing = *pacing;
                task.imaginator.slowdown = slowdown;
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
    let ran = cells::run_part(opts, "asynchrony", planned, 1)?;
    let mut s = format!(
        "\n## Asynchrony measured on outcomes\n\n`coi` imaginator, \"{}\", a new goal every {} frames, {} seeds × {} steps, one session at a time. Asynchronous: the policy acts on the newest goal and never waits; synchronous (the paper's Algorithm 2): at every {}th frame the policy waits for the goal imagined from it (lockstep frames wait for their action up to {} s, so a slow imagination stalls the env instead of costing a noop; in real time the env does not wait, and a late action is a missed one). Slowdown: `imaginator.slowdown` (each imagination sleeps (k − 1) × its own cost after it). Goal latency: from the source frame's render to the goal's arrival, mean of the episodes' medians. Goal age: frames from a goal's source frame to each action that followed it, mean of the episodes' medians and 99th percentiles. Decide: policy-proc's time from a frame to its action, waiting included.\n\n| pacing | imagination | mode | units | frames/s | goal latency p50, ms | goal age p50 / p99, frames | decide, ms per action | missed actions |\n|---|---|---|---|---|---|---|---|---|\n",
        EvalTask::Wood.instruction(),
        eval::EVERY,
        p.async_seeds,
        p.async_steps,
        eval::EVERY,
        SYNC_DEADLINE_MS / 1000,
    );
    let mut session_s = 0.0;
    let mut curves = Vec::new();
    for (name, pacing, slowdown, mode) in rows {
        let r = cells::named(&ran, &name)?;
        session_s += r.wall_s;
        let e = &r.episodes;
        let mut counts = vec![0u64; GOAL_AGE_BINS];
        for x in e {
            for (total, n) in counts.iter_mut().zip(&x.goal_age_counts) {
                *total += n;
            }
        }
        curves.push(Curve {
            panel: pacings.iter().position(|(n, _)| *n == pacing).unwrap_or(0),
            color: SLOWDOWNS.iter().position(|k| *k == slowdown).unwrap_or(0),
            dotted: mode == "synchronous",
            counts,
        });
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
            "| {pacing} | {cost} | {mode} | {} | {} | {} | {} / {} | {} | {} |",
            mean_ci_text(&units),
            mean_of(e, 0, |x| Some(x.env_fps)),
            mean_of(e, 1, |x| x.goal_latency_ms.map(|g| g.p50)),
            mean_of(e, 0, |x| x.goal_age_frames.map(|g| g.p50)),
            mean_of(e, 0, |x| x.goal_age_frames.map(|g| g.p99)),
            mean_of(e, 2, |x| Some(x.decide_ms)),
            e.iter().map(|x| x.missed_actions).sum::<u64>(),
        );
    }
    let legend: Vec<String> = SLOWDOWNS
        .iter()
        .map(|k| match k {
            1.0 => "imagination as measured".to_string(),
            k => format!("imagination x{k}"),
        })
        .collect();
    let panels: Vec<&str> = pacings.iter().map(|(n, _)| *n).collect();
    age_chart::chart(&panels, &curves, &legend, &figures.join("goal-age.png"))?;
    s += "\n![goal age when acted on, cumulative](figures/goal-age.png)\n";
    Ok((s, session_s))
}

/// The mean over the episodes that have a value, with `decimals`; "–" when none has one.
fn mean_of(
    episodes: &[EpisodeResult],
    decimals: usize,
    pick: impl Fn(&EpisodeResult) -> Option<f64>,
) -> String {
    let values: Vec<f64> = episodes.iter().filter_map(pick).collect();
    if values.is_empty() {
        return "–".into();
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    format!("{mean:.decimals$}")
}
