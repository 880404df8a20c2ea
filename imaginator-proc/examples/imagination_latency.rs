//! Cost of one `coi` imagination on this machine (tokenize, imagine, decode; then φ of the
//! imagined frame), on the golden validation frames:
//! `RAYON_NUM_THREADS=1 cargo run --release -p coi-imaginator --example imagination_latency [n]`.
//! Prints figures, asserts nothing. The instruction's text embedding is computed once and
//! cached, as imaginator-proc does (its first cost is printed apart).

use std::path::Path;
use std::time::Instant;

use anyhow::Context;

use candle_core::Device;
use coi_imaginator::coi::{CoiProducer, card_decoding};
use coi_models::TextEncoder;

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args().nth(1).map_or(Ok(300), |s| s.parse())?;
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights");
    let decoding = card_decoding(&weights.join("imaginator.json"))?;
    let minilm = TextEncoder::default_dir().context("all-MiniLM-L6-v2 not found (./setup.sh)")?;
    let mut producer = CoiProducer::open(&minilm, &weights, None, 8)?;
    let golden =
        candle_core::safetensors::load(weights.join("tiles.golden.safetensors"), &Device::Cpu)?;
    let frames = &golden["frame"];
    let count = frames.dim(0)?;
    let frames: Vec<Vec<u8>> = (0..count)
        .map(|i| frames.get(i)?.flatten_all()?.to_vec1::<u8>())
        .collect::<candle_core::Result<_>>()?;
    let mut out = vec![0u8; 64 * 64 * 3];
    let t = Instant::now();
    producer.imagine_frame(&frames[0], "collect wood", &mut out)?;
    let first = t.elapsed().as_secs_f64() * 1e3;
    let mut costs = Vec::with_capacity(n);
    for i in 0..n + 10 {
        let t = Instant::now();
        producer.imagine_frame(&frames[i % count], "collect wood", &mut out)?;
        let e = producer.goal_of(&out)?;
        std::hint::black_box(e);
        if i >= 10 {
            costs.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    costs.sort_by(f64::total_cmp);
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!("coi imagination + φ, {n} imaginations, {decoding:?}, RAYON_NUM_THREADS={threads}");
    println!(
        "  p50 {:.2} ms  p99 {:.2} ms  mean {:.2} ms  (first, with the text embedding: {first:.1} ms)",
        costs[n / 2],
        costs[n * 99 / 100],
        costs.iter().sum::<f64>() / n as f64
    );
    Ok(())
}
