//! The learned PolicyNet acting through the real runtime with the committed weights: with the
//! oracle's goals (env-bridge forks the world, imaginator-proc embeds the look-ahead), and a
//! bad weights file refused before acting.

use std::path::{Path, PathBuf};

use coi_tests::{deployment, pipeline_lock, run_task};

fn weights_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights")
}

fn task(name: &str, weights_dir: &Path, producer: &str, extra: &str) -> String {
    format!(
        r#"name = "{name}"
seed = 7
episodes = 1
weights_dir = "{}"
{extra}
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 150

[policy]
kind = "policy-net"

[imaginator]
enabled = true
producer = "{producer}"
every = 10

[[instructions]]
text = "chop a tree"
"#,
        weights_dir.display()
    )
}

#[test]
fn the_policy_net_acts_on_oracle_goals() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let oracle = "[oracle]\nevery = 10\nhorizon = 10\n";
    let run = run_task(
        dir.path(),
        &task("learned", &weights_dir(), "oracle", oracle),
        &deployment("learned"),
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let ep = run.episode(0);
    // Peaceful rules still keep Crafter's lava, and sampled actions follow goal arrival times,
    // so a walk into lava can end the episode early on another machine: that is the only
    // early end allowed.
    let steps = ep["steps"].as_u64().expect("steps");
    assert!(steps == 150 || ep["died"] == true, "{ep}");
    assert!(steps >= 20, "too short to test goals: {ep}");
    assert_eq!(ep["missed_actions"], 0, "{ep}");
    let goals = ep["goals"].as_u64().expect("goals");
    assert!(
        goals >= steps / 10,
        "one oracle goal every 10 frames, got {goals} in {steps} steps"
    );
    assert!(ep["goals_acted_on"].as_u64().expect("acted on") > 0);
    // Every goal is a goal map of the policy's size, and none is the zero ("no goal") map.
    let card: serde_json::Value = serde_json::from_slice(
        &std::fs::read(weights_dir().join("policy_net.json")).expect("policy card"),
    )
    .expect("card json");
    let dim = card["config"]["goal_dim"].as_u64().expect("goal_dim");
    assert_eq!(ep["goal_dims"], serde_json::json!([dim]), "{ep}");
    assert_eq!(ep["goal_producers"], serde_json::json!(["oracle"]), "{ep}");
    let norm = ep["smallest_goal_norm"].as_f64().expect("norm");
    assert!(norm > 0.1, "a goal close to the zero map: norm {norm}");
}

#[test]
fn a_bad_weights_file_is_refused_before_acting() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("weights");
    std::fs::create_dir_all(&bad).expect("dir");
    for name in ["policy_net.json", "text_prior.json", "memory.json"] {
        let _ = std::fs::copy(weights_dir().join(name), bad.join(name));
    }
    let good = std::fs::read(weights_dir().join("policy_net.safetensors")).expect("weights");
    std::fs::write(bad.join("policy_net.safetensors"), &good[..good.len() / 3]).expect("truncated");
    let run = run_task(
        dir.path(),
        &task("bad", &bad, "noise", ""),
        &deployment("bad"),
    );
    assert!(!run.output.status.success());
    let stderr = run.stderr();
    assert!(
        stderr.contains("not retried"),
        "a setup problem is not restarted: {stderr}"
    );
    let log = std::fs::read_to_string(run.run_dir.expect("run dir").join("logs/policy-proc.log"))
        .expect("log");
    assert!(
        log.contains("policy_net.safetensors") && log.contains("refusing to start"),
        "{log}"
    );
}

/// Pixel rows of strip row `row` (0: source frames, 1: imaginations, 2: k steps later) in
/// column `col`: the strip draws 64×64 frames at scale 2 with 4-px gaps.
fn strip_cell(img: &image::RgbImage, row: u32, col: u32) -> Vec<u8> {
    let (side, gap) = (128u32, 4u32);
    let (x0, y0) = (gap + col * (side + gap), gap + row * (side + gap));
    let mut out = Vec::new();
    for y in y0..y0 + side {
        for x in x0..x0 + side {
            out.extend_from_slice(&img.get_pixel(x, y).0);
        }
    }
    out
}

#[test]
fn the_imaginator_imagines_through_the_runtime() {
    imagines_through_the_runtime("coi");
}

#[test]
fn the_latent_diffusion_imaginator_imagines_through_the_runtime() {
    imagines_through_the_runtime("latent-diffusion");
}

fn imagines_through_the_runtime(producer: &str) {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let toml = task(
        &format!("imagined-{producer}"),
        &weights_dir(),
        producer,
        // Paced in real time: in lockstep a 1-ms PolicyNet finishes 80 frames before the
        // imaginator (tens of ms per imagination) can keep up with one every 10 frames.
        "strip_every = 10\ngif_every = 3\n[pacing]\nmode = \"real-time\"\nfps = 40\n",
    )
    .replace("episode_length = 150", "episode_length = 80");
    let run = run_task(
        dir.path(),
        &toml,
        &deployment(&format!("imagined-{producer}")),
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let ep = run.episode(0);
    let steps = ep["steps"].as_u64().expect("steps");
    assert!(steps == 80 || ep["died"] == true, "{ep}");
    let goals = ep["goals"].as_u64().expect("goals");
    assert!(
        goals >= steps / 10 / 2,
        "imaginations every 10 frames: {goals} in {steps}"
    );
    assert!(
        ep["smallest_goal_norm"].as_f64().expect("norm") > 0.1,
        "{ep}"
    );
    assert_eq!(ep["goal_producers"], serde_json::json!([producer]), "{ep}");
    let results = run.run_dir.expect("run dir").join("results");
    let strip = image::open(results.join("episode-00000.png"))
        .expect("strip")
        .to_rgb8();
    assert_eq!(strip.height(), 3 * 132 + 4, "frame | imagination | k later");
    let cols = (strip.width() - 4) / 132;
    assert!(cols >= 2, "{cols} columns");
    // Imaginations are drawn (not the grey of a missing one). `coi` pastes exact tiles, so a
    // copy of the frame it imagined from would be byte-equal: some must differ. (A pixel
    // decoder changes every frame it draws, so for `latent-diffusion` that says nothing.)
    let grey = [90u8, 90, 90].repeat(128 * 128);
    let mut differs = 0;
    for c in 0..cols {
        let (src, im) = (strip_cell(&strip, 0, c), strip_cell(&strip, 1, c));
        assert_ne!(im, grey, "column {c}: no imagination");
        differs += usize::from(src != im);
    }
    if producer == "coi" {
        assert!(differs > 0, "every imagination is a copy of its frame");
    }
    let gif = std::fs::File::open(results.join("episode-00000.gif")).expect("gif");
    let frames = image::AnimationDecoder::into_frames(
        image::codecs::gif::GifDecoder::new(std::io::BufReader::new(gif)).expect("gif decoder"),
    )
    .count();
    assert!(
        frames as u64 >= steps / 3,
        "{frames} GIF frames for {steps} steps"
    );
}
