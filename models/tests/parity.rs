//! The committed models give Python's outputs on their golden vectors (no torch needed: the
//! inputs and outputs are in `weights/*.golden.safetensors`): the PolicyNet, the tile
//! tokenizer, the `coi` Imaginator and the `latent-diffusion` one. `COI_IMAGINATOR_WEIGHTS`
//! points the Imaginator checks at another folder (a fresh export).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use coi_models::latent_diffusion::frame_tensor;
use coi_models::tiles::{TILES, WORLD_TILES, light_world};
use coi_models::{
    Decoding, Imaginator, LatentDiffusion, Lighting, PolicyNet, Sampling, TextConditioning,
    Tokenizer,
};

fn weights(name: &str) -> PathBuf {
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
fn goal_generator_matches_pytorch_golden_vectors() {
    let generator =
        coi_models::GoalGenerator::open(&weights("goal_generator.safetensors")).expect("weights");
    let golden =
        candle_core::safetensors::load(weights("goal_generator.golden.safetensors"), &Device::Cpu)
            .expect("golden vectors");
    let out = generator
        .forward(&golden["imagined"], &golden["frame"], &golden["text"])
        .expect("forward");
    let err = max_abs_diff(&out, &golden["goal"]);
    assert!(err <= 1e-4, "max abs error {err}");
    // The trained correction is not the identity path (its last layer starts at zero).
    let moved = max_abs_diff(&out, &golden["imagined"]);
    assert!(
        moved > 1e-2,
        "the generator returns φ(imagination) unchanged ({moved})"
    );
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

fn imaginator_dir() -> PathBuf {
    std::env::var_os("COI_IMAGINATOR_WEIGHTS").map_or_else(|| weights(""), PathBuf::from)
}

fn golden(path: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(path, &Device::Cpu).expect("golden vectors")
}

fn rows_i64(t: &Tensor) -> Vec<Vec<i64>> {
    t.to_dtype(DType::I64)
        .and_then(|t| t.to_vec2::<i64>())
        .expect("int rows")
}

#[test]
fn the_tokenizer_encodes_and_decodes_as_python_does() {
    let tok = Tokenizer::open(&weights("tiles.safetensors")).expect("tokenizer");
    let g = golden(&weights("tiles.golden.safetensors"));
    let n = g["frame"].dim(0).expect("frames");
    let levels: Vec<i64> = g["level"].to_vec1::<i64>().expect("levels");
    let sleeping: Vec<i64> = g["sleeping"].to_vec1::<i64>().expect("sleeping");
    let tokens = rows_i64(&g["tokens"]);
    let inventory = rows_i64(&g["inventory"]);
    let mut lit_frames = 0;
    for i in 0..n {
        let frame: Vec<u8> = g["frame"]
            .get(i)
            .and_then(|f| f.flatten_all())
            .and_then(|f| f.to_vec1::<u8>())
            .expect("frame");
        let (mode, lighting) = tok.estimate_lighting(&frame);
        // Modes list every daylight level awake, then every level asleep.
        let per_state = (tok.modes().len() / 2) as i64;
        assert_eq!(
            mode as i64,
            levels[i] + sleeping[i] * per_state,
            "frame {i}: lighting mode"
        );
        assert_eq!(lighting, tok.modes()[mode], "frame {i}");
        lit_frames += usize::from(lighting != Lighting::UNLIT);
        let (got, _) = tok.encode(&frame);
        let want: Vec<usize> = tokens[i].iter().map(|&t| t as usize).collect();
        assert_eq!(got.to_vec(), want, "frame {i}: tokens");
        let mut decoded = vec![0u8; 64 * 64 * 3];
        tok.decode(&got, lighting, &mut decoded);
        let want: Vec<u8> = g["decoded"]
            .get(i)
            .and_then(|f| f.flatten_all())
            .and_then(|f| f.to_vec1::<u8>())
            .expect("decoded");
        assert!(decoded == want, "frame {i}: decoded pixels differ");
        assert_eq!(tok.read_inventory(&got).to_vec(), inventory[i], "frame {i}");
    }
    assert!(lit_frames >= 4, "the golden frames must include lit ones");
}

#[test]
fn the_imaginator_matches_pytorch_golden_vectors() {
    let net = check_imaginator(&imaginator_dir());
    assert_eq!(net.config().text_conditioning, TextConditioning::Sentence);
}

/// A small Imaginator that reads MiniLM's token states through learned goal queries
/// (`train_imaginator --text-conditioning goal_queries`, 20 steps at width 32: the command is
/// in its card), so the path is checked even while the committed model reads sentences.
#[test]
fn the_goal_query_imaginator_matches_pytorch_golden_vectors() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/imaginator-goal-queries");
    let net = check_imaginator(&dir);
    assert_eq!(
        net.config().text_conditioning,
        TextConditioning::GoalQueries
    );
}

/// Checks the Imaginator in `dir` against its golden vectors: logits of both nets, then the
/// imaginations of both decodings.
fn check_imaginator(dir: &Path) -> Imaginator {
    let net = Imaginator::open(&dir.join("imaginator.safetensors")).expect("imaginator");
    let g = golden(&dir.join("imaginator.golden.safetensors"));
    let cur = g["cur"].to_dtype(DType::U32).expect("cur");
    let n = cur.dim(0).expect("rows");
    let keep = vec![true; n];
    let k = g["k"].to_dtype(DType::U32).expect("k");
    let instructed = g["instructed"].to_dtype(DType::U32).expect("instructed");
    let (shift, inv) = net
        .motion_logits(&cur, &g["text"], &keep, &k, &instructed)
        .expect("motion");
    let canvas = g["canvas"].to_dtype(DType::U32).expect("canvas");
    let x_t = g["x_t"].to_dtype(DType::U32).expect("x_t");
    let paint = net
        .painter_logits(&x_t, &canvas, &g["text"], &keep, &k, &instructed)
        .expect("painter");
    let null =
        Tensor::full(net.config().codes as u32 + 1, canvas.dims(), &Device::Cpu).expect("null");
    let paint_null = net
        .painter_logits(&x_t, &null, &g["text"], &vec![false; n], &k, &instructed)
        .expect("painter");
    for (name, got) in [
        ("shift_logits", &shift),
        ("inventory_logits", &inv),
        ("paint_logits", &paint),
        ("paint_null_logits", &paint_null),
    ] {
        let err = max_abs_diff(got, &g[name]);
        assert!(err <= 1e-3, "{name}: max abs error {err}");
    }
    let cur_rows = rows_i64(&g["cur"]);
    let text: Vec<Vec<f32>> = (0..n)
        .map(|i| {
            g["text"]
                .get(i)
                .and_then(|t| t.flatten_all())
                .and_then(|t| t.to_vec1::<f32>())
                .expect("text row")
        })
        .collect();
    let ks = g["k"].to_vec1::<i64>().expect("k");
    let counts = rows_i64(&g["cur_counts"]);
    for (prefix, how) in [
        (
            "",
            Decoding {
                steps: 4,
                text_scale: 1.0,
                image_scale: 1.0,
                change_threshold: None,
            },
        ),
        (
            "guided_",
            Decoding {
                steps: 4,
                text_scale: 2.0,
                image_scale: 1.5,
                change_threshold: Some(0.7),
            },
        ),
    ] {
        let world = rows_i64(&g[&format!("{prefix}world")]);
        let shift = rows_i64(&g[&format!("{prefix}shift")]);
        let inventory = rows_i64(&g[&format!("{prefix}inventory")]);
        // A tile whose two likeliest codes are within float noise may decode either way in
        // candle and PyTorch (and move the later rounds' order); anything more is a bug.
        let (mut tiles, mut differ) = (0, 0);
        for i in 0..n {
            let cur: [usize; TILES] = std::array::from_fn(|t| cur_rows[i][t] as usize);
            let cur_counts: [i64; 16] = std::array::from_fn(|j| counts[i][j]);
            let im = net
                .imagine(&cur, &text[i], ks[i] as usize, how, &cur_counts)
                .expect("imagine");
            assert_eq!(
                (im.shift.0, im.shift.1),
                (shift[i][0], shift[i][1]),
                "{prefix}row {i}: shift"
            );
            let inv: Vec<i64> = im.inventory.iter().map(|&c| c as i64).collect();
            assert_eq!(inv, inventory[i], "{prefix}row {i}: inventory");
            let w: Vec<i64> = im.world.iter().map(|&c| c as i64).collect();
            assert_eq!(w.len(), WORLD_TILES);
            tiles += w.len();
            differ += w.iter().zip(&world[i]).filter(|(a, b)| a != b).count();
        }
        assert!(
            differ * 100 <= 3 * tiles,
            "{prefix}decoding: {differ} of {tiles} world tiles differ from PyTorch's"
        );
    }
    net
}

fn pixels(t: &Tensor, row: usize) -> Vec<u8> {
    t.get(row)
        .and_then(|f| f.flatten_all())
        .and_then(|f| f.to_vec1::<u8>())
        .expect("frame")
}

#[test]
fn latent_diffusion_matches_pytorch_golden_vectors() {
    let dir = imaginator_dir();
    let net =
        LatentDiffusion::open(&dir.join("latent_diffusion.safetensors")).expect("latent diffusion");
    let g = golden(&dir.join("latent_diffusion.golden.safetensors"));
    let n = g["frames"].dim(0).expect("rows");
    let frames: Vec<Vec<u8>> = (0..n).map(|i| pixels(&g["frames"], i)).collect();
    let x = Tensor::cat(
        &frames
            .iter()
            .map(|f| frame_tensor(f))
            .collect::<candle_core::Result<Vec<_>>>()
            .expect("frames"),
        0,
    )
    .expect("batch");
    let latent = net.encode(&x).expect("encode");
    let decoded = net.decode(&g["latent"]).expect("decode");
    let keep: Vec<bool> = g["keep_text"]
        .to_vec1::<u8>()
        .expect("keep")
        .iter()
        .map(|&b| b == 1)
        .collect();
    let k = g["k"].to_dtype(DType::U32).expect("k");
    let instructed = g["instructed"].to_dtype(DType::U32).expect("instructed");
    let ctx = net
        .context(&g["text"], &keep, &k, &instructed)
        .expect("context");
    let t: Vec<u32> = g["t"]
        .to_vec1::<i64>()
        .expect("t")
        .iter()
        .map(|&t| t as u32)
        .collect();
    let eps = net.eps(&g["noise"], &g["latent"], &t, &ctx).expect("unet");
    for (name, got) in [("latent", &latent), ("decoded", &decoded), ("eps", &eps)] {
        let err = max_abs_diff(got, &g[name]);
        assert!(err <= 1e-3, "{name}: max abs error {err}");
    }
    let text = g["text"].to_vec2::<f32>().expect("text");
    let ks = g["k"].to_vec1::<i64>().expect("k");
    for (name, how) in [
        (
            "imagined",
            Sampling {
                steps: 4,
                text_scale: 1.0,
                image_scale: 1.0,
            },
        ),
        (
            "text_guided",
            Sampling {
                steps: 4,
                text_scale: 4.0,
                image_scale: 1.0,
            },
        ),
        (
            "guided",
            Sampling {
                steps: 4,
                text_scale: 3.0,
                image_scale: 1.5,
            },
        ),
    ] {
        for i in 0..n {
            let noise = g["noise"].narrow(0, i, 1).expect("noise");
            let got = net
                .imagine(&frames[i], &text[i], ks[i] as usize, how, &noise)
                .expect("imagine");
            let want = pixels(&g[name], i);
            // Rounding to bytes may go either way where a value is within float noise of .5.
            let off: Vec<u8> = got.iter().zip(&want).map(|(a, b)| a.abs_diff(*b)).collect();
            let worst = off.iter().copied().max().unwrap_or(0);
            let moved = off.iter().filter(|&&d| d > 0).count();
            assert!(
                worst <= 2 && moved * 100 <= off.len(),
                "{name} row {i}: {moved} bytes differ from PyTorch's, by up to {worst}"
            );
        }
    }
}

#[test]
fn lighting_an_unlit_frame_equals_decoding_it_lit() {
    let tok = Tokenizer::open(&weights("tiles.safetensors")).expect("tokenizer");
    let g = golden(&weights("tiles.golden.safetensors"));
    let mut lit_frames = 0;
    for i in 0..g["frame"].dim(0).expect("frames") {
        let (tokens, lighting) = tok.encode(&pixels(&g["frame"], i));
        if lighting == Lighting::UNLIT {
            continue;
        }
        lit_frames += 1;
        let (mut unlit, mut lit) = (vec![0u8; 64 * 64 * 3], vec![0u8; 64 * 64 * 3]);
        tok.decode(&tokens, Lighting::UNLIT, &mut unlit);
        tok.decode(&tokens, lighting, &mut lit);
        assert_ne!(unlit, lit, "frame {i}: lighting changed nothing");
        light_world(&mut unlit, lighting);
        assert!(
            unlit == lit,
            "frame {i}: light_world differs from the lit decode"
        );
    }
    assert!(lit_frames >= 4, "the golden frames must include lit ones");
}
