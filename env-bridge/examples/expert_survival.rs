//! How long the scripted expert lives on stock Crafter rules (zombies, night, hunger), with and
//! without its survival behaviour, following "collect wood" then "collect stone" alternately.
//! `cargo run --release -p coi-env-bridge --example expert_survival -- [seeds] [max_steps]`

use coi_env_bridge::Crafter;
use coi_expert::{Expert, ExpertConfig};
use coi_protocol::PythonEnv;
use coi_protocol::payload::{FRAME_BYTES, WorldState};
use coi_world::Rules;
use coi_world::Task;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).map_or(Ok(8), |s| s.parse())?;
    let max_steps: u32 = args.get(2).map_or(Ok(3000), |s| s.parse())?;
    let rules = Rules {
        episode_length: max_steps,
        ..Rules::default()
    };
    let crafter = Crafter::open(&PythonEnv::locate().map_err(anyhow::Error::msg)?, &rules)?;
    let mut pixels = Box::new([0u8; FRAME_BYTES]);
    // SAFETY: plain old data.
    let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
    for survival in [false, true] {
        let mut lives = Vec::new();
        for seed in 0..seeds {
            crafter.reset(7000 + seed, &mut pixels, &mut state)?;
            let mut expert = Expert::new(ExpertConfig { survival });
            let mut step = 0u32;
            loop {
                if step.is_multiple_of(100) {
                    let task = if (step / 100).is_multiple_of(2) {
                        Task::CollectWood
                    } else {
                        Task::CollectStone
                    };
                    expert.set_task(Some(task), &state);
                }
                let action = expert.decide(&state);
                let out = crafter.step(action, &mut pixels, &mut state)?;
                step += 1;
                if out.done {
                    break;
                }
            }
            lives.push(step);
        }
        let mean = lives.iter().map(|&l| f64::from(l)).sum::<f64>() / lives.len() as f64;
        let mut sorted = lives.clone();
        sorted.sort_unstable();
        println!(
            "survival {survival:<5}: mean {mean:.0} steps, median {} (cap {max_steps}); per seed {lives:?}",
            sorted[sorted.len() / 2]
        );
    }
    Ok(())
}
