//! The report's runs that are not `coi eval` cells (chains, asynchrony, faults, the showcase):
//! each is a named task file run as one session, kept with its episodes' results, so an
//! interrupted report resumes where it stopped and a changed task or changed weights runs again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use coi_dataset::index::{read_json, write_json};
use coi_runtime::results::EpisodeResult;
use coi_runtime::session::{self, RunOptions};
use coi_runtime::task::TaskFile;
use serde::{Deserialize, Serialize};

use crate::eval::{Method, binaries_fingerprint, weights_fingerprint};
use crate::workers;

/// One run to make: its name (its folder), its task and the method it evaluates.
#[derive(Debug, Clone)]
pub struct Planned {
    /// Folder name under the part's folder; also the key of its results.
    pub name: String,
    /// The task file.
    pub task: TaskFile,
    /// Whose weights it acts with (for the fingerprint that decides a rerun).
    pub method: Method,
}

/// A finished run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Ran {
    /// Its name.
    pub name: String,
    /// The task file it ran, as JSON (a stored run is kept only if this is unchanged).
    pub task: serde_json::Value,
    /// Fingerprint of the weights it acted with.
    pub weights: Option<String>,
    /// Fingerprint of the process binaries it ran (a rebuilt process runs it again).
    pub binaries: String,
    /// Each episode's results, in episode order.
    pub episodes: Vec<EpisodeResult>,
    /// Seconds the session took.
    pub wall_s: f64,
}

/// Runs (or takes from `<out>/<part>`) every planned run of a report's part, `jobs` at a time.
pub fn run_part(
    opts: &super::ReportOptions,
    part: &str,
    planned: Vec<Planned>,
    jobs: usize,
) -> anyhow::Result<Vec<Ran>> {
    let dir = opts.out.join(part);
    run_all(part, &dir, planned, jobs, &opts.bin_dir, &opts.weights_dir)
}

/// The run named `name` of a part.
pub fn named<'a>(ran: &'a [Ran], name: &str) -> anyhow::Result<&'a Ran> {
    ran.iter()
        .find(|r| r.name == name)
        .with_context(|| format!("{name} did not run"))
}

/// Runs (or takes from `dir`) every planned run, `jobs` at a time, with a progress bar.
fn run_all(
    label: &str,
    dir: &Path,
    planned: Vec<Planned>,
    jobs: usize,
    bin_dir: &Path,
    weights_dir: &Path,
) -> anyhow::Result<Vec<Ran>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let binaries = binaries_fingerprint(bin_dir)?;
    let mut done = Vec::new();
    let mut todo = Vec::new();
    for p in planned {
        let task = serde_json::to_value(&p.task)?;
        let weights = weights_fingerprint(p.method, weights_dir)?;
        match read_json::<Ran>(&stored(dir, &p.name)) {
            Ok(ran) if ran.task == task && ran.weights == weights && ran.binaries == binaries => {
                done.push(ran)
            }
            _ => todo.push((p, task, weights)),
        }
    }
    let frames: u64 = todo
        .iter()
        .map(|(p, _, _)| p.task.episodes * (u64::from(p.task.rules.episode_length) + 1))
        .sum();
    let bar = workers::frames_bar(label, frames);
    let counter = Arc::new(AtomicU64::new(0));
    let ran = workers::run_queue(
        todo,
        jobs,
        |(p, task, weights), worker| {
            let fingerprints = (weights, binaries.clone());
            run_one(dir, p, task, fingerprints, worker, bin_dir, &counter)
        },
        |ran: &Ran| {
            let line = format!("{label}: {} in {:.0} s", ran.name, ran.wall_s);
            if bar.is_hidden() {
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        },
        || bar.set_position(counter.load(Ordering::Relaxed)),
    );
    bar.finish_and_clear();
    done.extend(ran?);
    Ok(done)
}

fn stored(dir: &Path, name: &str) -> PathBuf {
    dir.join(name).join("ran.json")
}

fn run_one(
    dir: &Path,
    planned: Planned,
    task: serde_json::Value,
    (weights, binaries): (Option<String>, String),
    worker: usize,
    bin_dir: &Path,
    counter: &Arc<AtomicU64>,
) -> anyhow::Result<Ran> {
    let started = Instant::now();
    let run_dir = dir.join(&planned.name);
    if run_dir.exists() {
        std::fs::remove_dir_all(&run_dir)
            .with_context(|| format!("removing {}", run_dir.display()))?;
    }
    let report = session::run(&RunOptions {
        task: planned.task.clone(),
        out_dir: dir.to_path_buf(),
        deployment: format!("report{}w{worker}", std::process::id()),
        bin_dir: bin_dir.to_path_buf(),
        progress: false,
        run_dir: Some(run_dir.clone()),
        frame_counter: Some(counter.clone()),
        log_episodes: false,
    })?;
    if let Some(why) = report.failure {
        bail!(
            "{} failed: {why} (logs in {})",
            planned.name,
            run_dir.join("logs").display()
        );
    }
    // A restarted env-bridge runs the episode it died in again: its last run counts.
    let episodes: Vec<EpisodeResult> = report
        .episodes
        .into_iter()
        .map(|e| (e.episode, e))
        .collect::<BTreeMap<_, _>>()
        .into_values()
        .collect();
    if episodes.len() as u64 != planned.task.episodes {
        bail!(
            "{}: {} episodes, {} planned",
            planned.name,
            episodes.len(),
            planned.task.episodes
        );
    }
    let ran = Ran {
        name: planned.name,
        task,
        weights,
        binaries,
        episodes,
        wall_s: started.elapsed().as_secs_f64(),
    };
    write_json(&stored(dir, &ran.name), &ran)?;
    Ok(ran)
}
