//! The committed PolicyNet weights give PyTorch's outputs on its golden vectors (no torch
//! needed: the inputs and outputs are in `weights/policy_net.golden.safetensors`).

use std::path::Path;

use candle_core::{Device, Tensor};
use coi_models::PolicyNet;

fn weights(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(name)
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .and_then(|d| d.abs())
        .and_then(|d| d.flatten_all())
        .and_then(|d| d.max(0))
        .and_then(|d| d.to_scalar::<f32>())
        .expect("comparing tensors")
}

#[test]
fn policy_net_matches_pytorch_golden_vectors() {
    let net = PolicyNet::open(&weights("policy_net.safetensors")).expect("weights");
    let golden =
        candle_core::safetensors::load(weights("policy_net.golden.safetensors"), &Device::Cpu)
            .expect("golden vectors");
    let (obs, goal) = (&golden["obs"], &golden["goal_frame"]);
    let emb = net.embed_goal(goal).expect("embed goal");
    let logits = net.forward(obs, &emb).expect("forward");
    let uncond = net
        .forward(obs, &emb.zeros_like().expect("zeros"))
        .expect("forward");
    // Guidance as PyTorch's guided_logits computes it: uncond + s · (cond − uncond).
    let (cond_pt, uncond_pt) = (&golden["logits"], &golden["logits_uncond"]);
    let guided_pt =
        (uncond_pt + ((cond_pt - uncond_pt).expect("sub") * 2.0).expect("mul")).expect("add");
    let guided = net.guided(obs, &emb, 2.0).expect("guided");
    let errors = [
        (
            "goal_embedding",
            max_abs_diff(&emb, &golden["goal_embedding"]),
        ),
        ("logits", max_abs_diff(&logits, &golden["logits"])),
        (
            "logits_uncond",
            max_abs_diff(&uncond, &golden["logits_uncond"]),
        ),
        ("logits_guided_2", max_abs_diff(&guided, &guided_pt)),
    ];
    for (name, err) in errors {
        assert!(err <= 1e-4, "{name}: max abs error {err}");
    }
}

#[test]
fn text_prior_matches_pytorch_golden_vectors() {
    let prior = coi_models::TextPrior::open(&weights("text_prior.safetensors")).expect("weights");
    let golden =
        candle_core::safetensors::load(weights("text_prior.golden.safetensors"), &Device::Cpu)
            .expect("golden vectors");
    let out = prior.forward(&golden["text"]).expect("forward");
    let err = max_abs_diff(&out, &golden["goal_embedding"]);
    assert!(err <= 1e-4, "max abs error {err}");
}

#[test]
fn memory_returns_a_stored_goal() {
    let memory = coi_models::Memory::open(&weights("memory.safetensors")).expect("memory");
    let ckpt =
        candle_core::safetensors::load(weights("memory.safetensors"), &Device::Cpu).expect("file");
    let text = ckpt["text"].to_vec2::<f32>().expect("texts");
    let obs = ckpt["obs"]
        .to_dtype(candle_core::DType::F32)
        .and_then(|t| t.to_vec2::<f32>())
        .expect("obs");
    let goal = ckpt["goal"]
        .to_dtype(candle_core::DType::F32)
        .and_then(|t| t.to_vec2::<f32>())
        .expect("goal");
    let entry_text = ckpt["entry_text"].to_vec1::<i64>().expect("entry_text");
    // Querying with an entry's own instruction and observation returns that entry's goal.
    let i = 17;
    let got = memory.retrieve(&text[entry_text[i] as usize], &obs[i]);
    assert_eq!(got, goal[i].as_slice());
}
