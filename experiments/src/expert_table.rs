//! `coi expert-table`: the scripted expert's success table through the real multi-process
//! runtime — one run per instruction, one episode per seed.

use std::path::Path;

use coi_world::Task;

use coi_runtime::session::{self, RunOptions};
use coi_runtime::task::TaskFile;

/// Runs every task the expert knows on `seeds` seeds and prints a markdown table.
pub fn expert_table(seeds: u64, first_seed: u64, steps: u32, bin_dir: &Path) -> anyhow::Result<()> {
    let out_dir = std::env::temp_dir().join(format!("coi-expert-table-{}", std::process::id()));
    println!(
        "Expert, evaluation rules (peaceful, no survival loss, constant daylight), seeds {first_seed}..{}, {steps} steps per episode, lockstep",
        first_seed + seeds - 1
    );
    println!(
        "| instruction | success | median steps to first success | mean units | steps to first success per seed |"
    );
    println!("|---|---|---|---|---|");
    for task in Task::ALL {
        let text = format!(
            r#"name = "expert-table"
seed = {first_seed}
episodes = {seeds}
record = false
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = {steps}
[policy]
kind = "expert"
survival = true
[imaginator]
enabled = false
[[instructions]]
text = "{}"
"#,
            task.instruction()
        );
        let task_file: TaskFile = toml::from_str(&text)?;
        let report = session::run(&RunOptions {
            task: task_file,
            out_dir: out_dir.clone(),
            deployment: format!("table{}", std::process::id()),
            bin_dir: bin_dir.to_path_buf(),
            progress: false,
            run_dir: None,
            frame_counter: None,
            log_episodes: true,
        })?;
        if let Some(failure) = report.failure {
            anyhow::bail!("{}: {failure}", task.instruction());
        }
        let firsts: Vec<Option<u64>> = report
            .episodes
            .iter()
            .map(|e| e.segments.first().and_then(|s| s.steps_to_success))
            .collect();
        let units: Vec<f64> = report
            .episodes
            .iter()
            .map(|e| e.segments.iter().map(|s| s.units).sum())
            .collect();
        let mut ok: Vec<u64> = firsts.iter().flatten().copied().collect();
        ok.sort_unstable();
        let median = ok.get(ok.len() / 2).map_or("-".into(), u64::to_string);
        let per_seed: Vec<String> = firsts
            .iter()
            .map(|f| f.map_or("-".into(), |n| n.to_string()))
            .collect();
        println!(
            "| {} | {}/{} | {median} | {:.1} | {} |",
            task.instruction(),
            ok.len(),
            report.episodes.len(),
            units.iter().sum::<f64>() / units.len().max(1) as f64,
            per_seed.join(" ")
        );
    }
    let _ = std::fs::remove_dir_all(&out_dir);
    Ok(())
}
