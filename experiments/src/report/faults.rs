//! Faults measured on outcomes: the `coi` imaginator SIGKILLed at fixed frames of the longest
//! chain, against the same chain on the same seeds without faults. Both run at 30 frames/s, so
//! that the imaginator, restarted in about a second, lives between two kills (in lockstep the
//! env outruns a restart by hundreds of frames, and the next kill would find it still loading).
//! They run one at a time, as the asynchrony part's sessions: a deadline missed is then the
//! deployment's own, not another session's on the same cores.

use std::fmt::Write as _;

use coi_runtime::stalls;
use coi_runtime::task::Fault;
use coi_world::Pacing;

use super::cells::{self, Planned};
use super::chains;
use super::{ReportOptions, chain_rates, chain_task, mean_ci_text, rate_text};
use crate::eval::Method;

/// Frames per second of both runs.
const FPS: f64 = 30.0;

/// The imaginator's nice level in both runs (`[nice]`): on 2 cores a restarted imaginator
/// loading its model competes with the acting pair, and acting must win.
const IMAGINATOR_NICE: i32 = 10;

/// Runs the part and returns its table and the sessions' time.
pub(super) fn faults(opts: &ReportOptions) -> anyhow::Result<(String, f64)> {
    let p = opts.profile;
    let chain = chains::longest();
    let planned_kills = kills(p.chain_seeds, chain.episode_length(), p.kill_every);
    let mut planned = Vec::new();
    for killed in [false, true] {
        let mut task = chain_task(opts, chain, Method::Coi, p.chain_seeds, false)?;
        task.pacing = Pacing::RealTime { fps: FPS };
        task.nice.imaginator = IMAGINATOR_NICE;
        if killed {
            task.faults = planned_kills.clone();
            // Every kill is a restart, and the next kill may come soon after one.
            task.restart.max_restarts = planned_kills.len() as u32 + 10;
            task.restart.backoff_max_ms = 100;
        }
        planned.push(Planned {
            name: if killed { "killed" } else { "no-faults" }.into(),
            task,
            method: Method::Coi,
        });
    }
    let ran = cells::run_part(opts, "faults", planned, 1)?;
    let mut s = format!(
        "\n## Faults measured on outcomes\n\nThe `coi` imaginator SIGKILLed at every {}th frame of the {} chain ({} seeds, {FPS} frames/s, one session at a time, the imaginator at nice level {IMAGINATOR_NICE} in both runs; the supervisor restarts it, the policy keeps its last goal meanwhile), against the same chain without faults. A kill due while the imaginator is still restarting waits for it: kills landed counts the imaginator's restarts. Machine stalls: the times a watch thread on each CPU (in `coi`, sleeping 5 ms at a time) woke at least {} ms late, overlapping ones once: the machine ran nothing of ours for that long, and a frame has {:.0} ms. A missed action is counted in a stall when env-bridge reported it in a status window (about 250 ms) that held one.\n\n| run | kills planned | kills landed | whole chain, % | steps done (of {}) | deaths | frames short, deaths aside | missed actions | of them in a machine stall | machine stalls | actions without a goal after the first |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        p.kill_every,
        chain.name,
        p.chain_seeds,
        stalls::THRESHOLD.as_millis(),
        1000.0 / FPS,
        chain.steps.len(),
    );
    let mut session_s = 0.0;
    for (name, what, kills) in [
        ("no-faults", "no faults", 0),
        ("killed", "imaginator killed", planned_kills.len()),
    ] {
        let r = cells::named(&ran, name)?;
        session_s += r.wall_s;
        let e = &r.episodes;
        let (steps, whole) = chain_rates(chain, e);
        let done: Vec<f64> = (0..e.len())
            .map(|i| steps.iter().map(|s| s[i] / 100.0).sum())
            .collect();
        let landed = e
            .iter()
            .flat_map(|x| &x.restarts)
            .filter(|r| r.process == "imaginator-proc")
            .count();
        let short: u64 = e
            .iter()
            .filter(|x| !x.died)
            .map(|x| u64::from(chain.episode_length()).saturating_sub(x.steps))
            .sum();
        let _ = writeln!(
            s,
            "| {what} | {kills} | {landed} | {} | {} | {} | {short} | {} | {} | {} | {} |",
            rate_text(&whole),
            mean_ci_text(&done),
            e.iter().filter(|x| x.died).count(),
            e.iter().map(|x| x.missed_actions).sum::<u64>(),
            measured_sum(e.iter().map(|x| x.missed_actions_in_stalls)),
            measured_sum(e.iter().map(|x| x.machine_stalls)),
            e.iter()
                .map(|x| x.actions_that_lost_their_goal)
                .sum::<u64>(),
        );
    }
    Ok((s, session_s))
}

/// The sum of a count every episode measured, or "not measured" (a run from before the
/// count existed).
fn measured_sum(counts: impl Iterator<Item = Option<u64>>) -> String {
    counts
        .sum::<Option<u64>>()
        .map_or_else(|| "not measured".into(), |n| n.to_string())
}

/// imaginator-proc SIGKILLed at every `every`-th frame of every episode.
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
                    after_recovery: false,
                })
        })
        .collect()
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

    #[test]
    fn a_count_sums_only_where_every_episode_measured_it() {
        assert_eq!(measured_sum([Some(2), Some(0), Some(3)].into_iter()), "5");
        assert_eq!(measured_sum([Some(2), None].into_iter()), "not measured");
    }

    #[test]
    fn the_longest_chain_is_the_four_step_one() {
        let chain = chains::longest();
        assert_eq!(chain.steps.len(), 4, "{chain:?}");
    }
}
