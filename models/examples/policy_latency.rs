//! Per-frame latency of the PolicyNet at batch 1 on this machine (candle, CPU):
//! `cargo run --release -p coi-models --example policy_latency [frames]`. Prints figures,
//! asserts nothing; set RAYON_NUM_THREADS to choose candle's threads.

use std::path::Path;
use std::time::Instant;

use candle_core::{Device, Tensor};
use coi_models::PolicyNet;

fn main() -> anyhow::Result<()> {
    let frames: usize = std::env::args().nth(1).map_or(Ok(1000), |s| s.parse())?;
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/policy_net.safetensors");
    let net = PolicyNet::open(&weights)?;
    let obs = Tensor::zeros((1, 64, 64, 3), candle_core::DType::U8, &Device::Cpu)?;
    let goal_frame = obs.clone();
    let mut act = Vec::with_capacity(frames);
    let mut guided = Vec::with_capacity(frames);
    let mut embed = Vec::with_capacity(frames);
    for i in 0..frames + 50 {
        let t = Instant::now();
        let goal = net.embed_goal(&goal_frame)?;
        let e = t.elapsed();
        let t = Instant::now();
        let logits = net.forward(&obs, &goal)?.to_vec2::<f32>()?;
        let a = t.elapsed();
        std::hint::black_box(logits);
        let t = Instant::now();
        let logits = net.guided(&obs, &goal, 2.0)?.to_vec2::<f32>()?;
        let g = t.elapsed();
        std::hint::black_box(logits);
        if i >= 50 {
            act.push(a.as_secs_f64() * 1e3);
            guided.push(g.as_secs_f64() * 1e3);
            embed.push(e.as_secs_f64() * 1e3);
        }
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (
            v[v.len() / 2],
            v[v.len() * 99 / 100],
            v.iter().sum::<f64>() / v.len() as f64,
        )
    };
    let (p50, p99, mean) = stats(&mut act);
    let (g50, g99, gmean) = stats(&mut guided);
    let (e50, e99, emean) = stats(&mut embed);
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!("PolicyNet batch 1, {frames} frames, RAYON_NUM_THREADS={threads}");
    println!(
        "  act on a frame (frame encoder + head): p50 {p50:.3} ms  p99 {p99:.3} ms  mean {mean:.3} ms"
    );
    println!(
        "  act with guidance 2 (encoder once, head twice): p50 {g50:.3} ms  p99 {g99:.3} ms  mean {gmean:.3} ms"
    );
    println!(
        "  embed a goal (φ, once per goal):       p50 {e50:.3} ms  p99 {e99:.3} ms  mean {emean:.3} ms"
    );
    Ok(())
}
