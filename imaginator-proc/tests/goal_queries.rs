//! The `coi` producer gives an Imaginator that reads token states (`text_conditioning =
//! goal_queries`) MiniLM's token states of the instruction, not its sentence embedding: the
//! committed weights with the small goal-query Imaginator of `models/tests/data` in place.

use std::path::{Path, PathBuf};

use candle_core::Device;
use coi_imaginator::FrameImaginator;
use coi_imaginator::coi::{CoiProducer, card_decoding};
use coi_models::{Imaginator, TextEncoder, Tokenizer};
use coi_protocol::config::GoalPath;

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// The committed weights with the goal-query Imaginator in place of the committed one.
fn weights_with_goal_queries() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("coi-goal-queries-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch folder");
    for entry in std::fs::read_dir(models().join("weights")).expect("weights") {
        let path = entry.expect("entry").path();
        std::fs::copy(&path, dir.join(path.file_name().expect("name"))).expect("copy");
    }
    for name in ["imaginator.safetensors", "imaginator.json"] {
        let small = models()
            .join("tests/data/imaginator-goal-queries")
            .join(name);
        std::fs::copy(small, dir.join(name)).expect("copy");
    }
    dir
}

/// Removes the scratch weights folder however the test ends.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_goal_query_imaginator_is_given_the_instructions_token_states() {
    let scratch = Scratch(weights_with_goal_queries());
    let dir = &scratch.0;
    let minilm = TextEncoder::default_dir().expect("all-MiniLM-L6-v2 in the venv (./setup.sh)");
    let golden = candle_core::safetensors::load(dir.join("tiles.golden.safetensors"), &Device::Cpu)
        .expect("golden frames");
    let frames = golden["frame"].dim(0).expect("frames");
    let mut producer =
        CoiProducer::open(&minilm, dir, None, 8, GoalPath::Identity).expect("producer");
    let tok = Tokenizer::open(&dir.join("tiles.safetensors")).expect("tokenizer");
    let net = Imaginator::open(&dir.join("imaginator.safetensors")).expect("imaginator");
    let how = card_decoding(&dir.join("imaginator.json")).expect("decoding");
    let encoder = TextEncoder::open(&minilm).expect("MiniLM");
    // The producer's imagination against one made by hand from the token states, and from the
    // sentence embedding where the two differ (the small model does not always tell them apart).
    let mut told_apart = 0;
    for i in 0..frames {
        let frame = golden["frame"]
            .get(i)
            .and_then(|f| f.flatten_all())
            .and_then(|f| f.to_vec1::<u8>())
            .expect("a frame");
        for instruction in ["collect wood", "drink water", "place a crafting table"] {
            let by_hand = |text: &[f32]| {
                let (mut tokens, lighting) = tok.encode(&frame);
                let im = net
                    .imagine(&tokens, text, 8, how, &tok.read_inventory(&tokens))
                    .expect("imagine");
                tokens[..im.world.len()].copy_from_slice(&im.world);
                tok.draw_inventory(&mut tokens, &im.inventory);
                let mut out = vec![0u8; frame.len()];
                tok.decode(&tokens, lighting, &mut out);
                out
            };
            let from_states = by_hand(&encoder.states(instruction).expect("states"));
            let from_sentence = by_hand(&encoder.embed(instruction).expect("embedding"));
            told_apart += usize::from(from_states != from_sentence);
            let mut imagined = vec![0u8; frame.len()];
            producer
                .imagine_frame(&frame, instruction, &mut imagined)
                .expect("imagining");
            assert!(
                imagined == from_states,
                "frame {i}, {instruction:?}: the producer did not imagine from the token states"
            );
        }
    }
    assert!(
        told_apart > 0,
        "no frame imagined apart from the two inputs, so the test could not tell them apart"
    );
}
