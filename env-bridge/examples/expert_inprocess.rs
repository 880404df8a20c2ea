//! The scripted expert's success table, without IPC: Crafter and the expert in one process
//! (the same expert code policy-proc runs). Per instruction × seed: success, steps to the
//! first success, units gained within the step budget.
//! `cargo run --release -p coi-env-bridge --example expert_inprocess -- [seeds] [steps] [rules-json]`

use coi_env_bridge::Crafter;
use coi_expert::{Expert, ExpertConfig};
use coi_protocol::PythonEnv;
use coi_protocol::payload::{FRAME_BYTES, WorldState};
use coi_world::Rules;
use coi_world::Task;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).map_or(Ok(10), |s| s.parse())?;
    let max_steps: u64 = args.get(2).map_or(Ok(300), |s| s.parse())?;
    let rules: Rules = serde_json::from_str(args.get(3).map_or("{}", String::as_str))?;
    let crafter = Crafter::open(&PythonEnv::locate().map_err(anyhow::Error::msg)?, &rules)?;
    let mut pixels = Box::new([0u8; FRAME_BYTES]);
    // SAFETY: plain old data.
    let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
    println!(
        "| instruction            | success | median steps to first | mean units in {max_steps} steps | steps to first success per seed |"
    );
    println!("|---|---|---|---|---|");
    for task in Task::ALL {
        let mut firsts = Vec::new();
        let mut units = Vec::new();
        for seed in 0..seeds {
            crafter.reset(1000 + seed, &mut pixels, &mut state)?;
            let start = *state;
            let mut expert = Expert::new(ExpertConfig { survival: true });
            expert.set_task(Some(task), &state);
            let mut first = None;
            let mut most = 0.0f64;
            for step in 1..=max_steps {
                let action = expert.decide(&state);
                let out = crafter.step(action, &mut pixels, &mut state)?;
                most = most.max(task.progress(&start, &state));
                if first.is_none() && task.succeeded(&start, &state) {
                    first = Some(step);
                }
                if out.done {
                    break;
                }
            }
            firsts.push(first);
            units.push(most);
        }
        let ok: Vec<u64> = firsts.iter().flatten().copied().collect();
        let mut sorted = ok.clone();
        sorted.sort();
        let median = sorted.get(sorted.len() / 2).copied();
        let firsts: Vec<String> = firsts
            .iter()
            .map(|f| f.map_or("-".into(), |n| n.to_string()))
            .collect();
        let mean_units = units.iter().sum::<f64>() / units.len() as f64;
        println!(
            "| {:<22} | {:>2}/{} | {:>6} | {:>10.1} | {} |",
            task.instruction(),
            ok.len(),
            seeds,
            median.map_or("-".into(), |m| m.to_string()),
            mean_units,
            firsts.join(" ")
        );
    }
    Ok(())
}
