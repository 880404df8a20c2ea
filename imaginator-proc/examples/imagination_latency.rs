//! Cost of one imagination on this machine (frame in → imagined frame out; then its goal: φ
//! of the imagined frame, through the Goal Generator where the card chose it), on the golden
//! validation frames:
//! `RAYON_NUM_THREADS=1 cargo run --release -p coi-imaginator --example imagination_latency [n] [coi|latent-diffusion]`.
//! Prints figures, asserts nothing. The instruction's text embedding is computed once and
//! cached, as imaginator-proc does (its first cost is printed apart).

use std::path::Path;
use std::time::Instant;

use anyhow::Context;

use candle_core::Device;
use coi_imaginator::FrameImaginator;
use coi_imaginator::coi::{CoiProducer, chosen_goal_path};
use coi_imaginator::latent_diffusion::LatentDiffusionProducer;
use coi_models::TextEncoder;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(Ok(300), |s| s.parse())?;
    let which = args.next().unwrap_or_else(|| "coi".into());
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights");
    let minilm = TextEncoder::default_dir().context("all-MiniLM-L6-v2 not found (./setup.sh)")?;
    let (mut imaginator, how): (Box<dyn FrameImaginator>, String) = match which.as_str() {
        "coi" => {
            let path = chosen_goal_path(&weights)?;
            let p = CoiProducer::open(&minilm, &weights, None, 8, path)?;
            let how = format!(
                "{:?}, goal path {path:?}",
                coi_imaginator::coi::card_decoding(&weights.join("imaginator.json"))?
            );
            (Box::new(p), how)
        }
        "latent-diffusion" => {
            let p = LatentDiffusionProducer::open(&minilm, &weights, None, 8, 0)?;
            let how = format!("{:?}", p.sampling());
            (Box::new(p), how)
        }
        other => anyhow::bail!("no imaginator {other:?}: coi or latent-diffusion"),
    };
    let golden =
        candle_core::safetensors::load(weights.join("tiles.golden.safetensors"), &Device::Cpu)?;
    let frames = &golden["frame"];
    let count = frames.dim(0)?;
    let frames: Vec<Vec<u8>> = (0..count)
        .map(|i| frames.get(i)?.flatten_all()?.to_vec1::<u8>())
        .collect::<candle_core::Result<_>>()?;
    let mut out = vec![0u8; 64 * 64 * 3];
    let t = Instant::now();
    imaginator.imagine_frame(&frames[0], "collect wood", &mut out)?;
    let first = t.elapsed().as_secs_f64() * 1e3;
    let mut costs = Vec::with_capacity(n);
    for i in 0..n + 10 {
        let t = Instant::now();
        imaginator.imagine_frame(&frames[i % count], "collect wood", &mut out)?;
        let frame = &frames[i % count];
        std::hint::black_box(imaginator.goal_of(frame, "collect wood", &out)?);
        if i >= 10 {
            costs.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    costs.sort_by(f64::total_cmp);
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!("{which} imagination + φ, {n} imaginations, {how}, RAYON_NUM_THREADS={threads}");
    println!(
        "  p50 {:.2} ms  p99 {:.2} ms  mean {:.2} ms  (first, with the text embedding: {first:.1} ms)",
        costs[n / 2],
        costs[n * 99 / 100],
        costs.iter().sum::<f64>() / n as f64
    );
    Ok(())
}
