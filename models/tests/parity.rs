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

/// The committed PolicyNet and its golden file.
fn policy_and_golden() -> (PolicyNet, std::collections::HashMap<String, Tensor>) {
    let net = PolicyNet::open(&weights("policy_net.safetensors")).expect("weights");
    let golden =
        candle_core::safetensors::load(weights("policy_net.golden.safetensors"), &Device::Cpu)
            .expect("golden vectors");
    (net, golden)
}

#[test]
fn policy_net_matches_pytorch_golden_vectors() {
    let (net, golden) = policy_and_golden();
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
        (
            "real_logits",
            max_abs_diff(&real_logits(&net, &golden, true), &golden["real_logits"]),
        ),
        (
            "real_logits_uncond",
            max_abs_diff(
                &real_logits(&net, &golden, false),
                &golden["real_logits_uncond"],
            ),
        ),
    ];
    for (name, err) in errors {
        assert!(err <= 1e-4, "{name}: max abs error {err}");
    }
}

/// Logits on the golden file's real Crafter frames, with their goal frames or with no goal.
fn real_logits(
    net: &PolicyNet,
    golden: &std::collections::HashMap<String, Tensor>,
    with_goal: bool,
) -> Tensor {
    let emb = net.embed_goal(&golden["real_goal_frame"]).expect("embed");
    let goal = if with_goal {
        emb
    } else {
        emb.zeros_like().expect("zeros")
    };
    net.forward(&golden["real_obs"], &goal).expect("forward")
}

/// Total variation distance between the softmaxes of two logit rows.
fn total_variation(a: &[f32], b: &[f32]) -> f32 {
    let softmax = |l: &[f32]| {
        let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = l.iter().map(|v| (v - max).exp()).collect();
        let sum: f32 = e.iter().sum();
        e.into_iter().map(|v| v / sum).collect::<Vec<_>>()
    };
    let (pa, pb) = (softmax(a), softmax(b));
    0.5 * pa.iter().zip(&pb).map(|(x, y)| (x - y).abs()).sum::<f32>()
}

/// Log-probability of `action` under softmax(`logits`).
fn log_prob(logits: &[f32], action: usize) -> f32 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = logits.iter().map(|v| (v - max).exp()).sum();
    logits[action] - max - sum.ln()
}

#[test]
fn a_goal_moves_the_policy_toward_the_experts_action() {
    // Real validation frames whose goal frame (a few steps ahead on the expert's path) shows
    // another view: with the goal, the committed policy must act differently than without it,
    // and the difference must favour what the expert did there.
    let (net, golden) = policy_and_golden();
    let cond = real_logits(&net, &golden, true)
        .to_vec2::<f32>()
        .expect("cond");
    let uncond = real_logits(&net, &golden, false)
        .to_vec2::<f32>()
        .expect("uncond");
    let actions = golden["real_action"].to_vec1::<i64>().expect("actions");
    let n = actions.len() as f32;
    let tv = cond
        .iter()
        .zip(&uncond)
        .map(|(c, u)| total_variation(c, u))
        .sum::<f32>()
        / n;
    let gain = actions
        .iter()
        .zip(cond.iter().zip(&uncond))
        .map(|(&a, (c, u))| log_prob(c, a as usize) - log_prob(u, a as usize))
        .sum::<f32>()
        / n;
    assert!(
        tv >= 0.05,
        "the goal barely moves the policy: mean total variation {tv}"
    );
    assert!(
        gain > 0.0,
        "the goal moves the policy away from the expert: mean log-likelihood change {gain}"
    );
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
