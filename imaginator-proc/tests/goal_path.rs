//! The `coi` producer's two goal paths on the committed weights: the identity path gives the
//! PolicyNet φ(imagination) as it is; the Goal Generator path gives the generator's goal for
//! φ(imagination), φ(frame) and the instruction, which is another goal.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use coi_imaginator::FrameImaginator;
use coi_imaginator::coi::CoiProducer;
use coi_models::{GoalGenerator, PolicyNet, TextEncoder};
use coi_protocol::config::GoalPath;

fn weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights")
}

fn golden_frame() -> Vec<u8> {
    let golden =
        candle_core::safetensors::load(weights().join("tiles.golden.safetensors"), &Device::Cpu)
            .expect("golden frames");
    golden["frame"]
        .get(0)
        .and_then(|f| f.flatten_all())
        .and_then(|f| f.to_vec1::<u8>())
        .expect("a frame")
}

fn row(v: &[f32]) -> Tensor {
    Tensor::from_slice(v, (1, v.len()), &Device::Cpu).expect("tensor")
}

fn embed(policy: &PolicyNet, pixels: &[u8]) -> Vec<f32> {
    let t = Tensor::from_slice(pixels, (1, 64, 64, 3), &Device::Cpu).expect("frame");
    policy
        .embed_goal(&t)
        .and_then(|e| e.squeeze(0))
        .and_then(|e| e.to_vec1::<f32>())
        .expect("φ")
}

#[test]
fn the_goal_generator_path_gives_the_generators_goal_and_the_identity_path_phi() {
    let w = weights();
    let minilm = TextEncoder::default_dir().expect("all-MiniLM-L6-v2 in the venv (./setup.sh)");
    let instruction = "collect wood";
    let frame = golden_frame();
    let mut identity =
        CoiProducer::open(&minilm, &w, None, 8, GoalPath::Identity).expect("identity producer");
    let mut imagined = vec![0u8; frame.len()];
    identity
        .imagine_frame(&frame, instruction, &mut imagined)
        .expect("imagining");
    let cvae = CoiProducer::open(&minilm, &w, None, 8, GoalPath::Cvae).expect("cvae producer");
    assert_eq!(cvae.goal_path(), GoalPath::Cvae);

    let policy = PolicyNet::open(&w.join("policy_net.safetensors")).expect("policy");
    let phi = embed(&policy, &imagined);
    let by_identity = identity
        .goal_of(&frame, instruction, &imagined)
        .expect("identity goal");
    assert_eq!(by_identity, phi);

    let generator = GoalGenerator::open(&w.join("goal_generator.safetensors")).expect("generator");
    let encoder = TextEncoder::open(&minilm).expect("MiniLM");
    let text = encoder.embed(instruction).expect("text");
    let expected = generator
        .forward(&row(&phi), &row(&embed(&policy, &frame)), &row(&text))
        .and_then(|g| g.squeeze(0))
        .and_then(|g| g.to_vec1::<f32>())
        .expect("generated goal");
    let by_cvae = cvae
        .goal_of(&frame, instruction, &imagined)
        .expect("cvae goal");
    let off = by_cvae
        .iter()
        .zip(&expected)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        off <= 1e-5,
        "the producer's goal is not the generator's ({off})"
    );
    let moved = by_cvae
        .iter()
        .zip(&phi)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        moved > 1e-2,
        "the generator left φ(imagination) unchanged ({moved})"
    );
}
