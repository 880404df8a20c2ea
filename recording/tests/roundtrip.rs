//! Write an episode, read it back; a damaged chunk is refused with its file name.

use coi_protocol::payload::{FRAME_BYTES, WorldState};
use coi_recording::{Episode, EpisodeMeta, EpisodeWriter, ReadError, StepRow};

fn meta(chunk_steps: usize) -> EpisodeMeta {
    EpisodeMeta {
        format: EpisodeMeta::FORMAT,
        episode: 3,
        seed: 77,
        rules: serde_json::json!({"peaceful": true}),
        chunk_steps,
        steps: 0,
        chunks: 0,
        instructions: Default::default(),
        event_names: Vec::new(),
        complete: false,
        died: false,
    }
}

fn state(step: u64) -> WorldState {
    // SAFETY: plain old data.
    let mut s: WorldState = unsafe { std::mem::zeroed() };
    s.step = step;
    s.player_x = 32 + step as i32;
    s.player_y = 32;
    s.inventory[0] = 9;
    // One more wood at step 3 and one more collect_wood.
    s.inventory[5] = u8::from(step >= 3);
    s.achievements[6] = u32::from(step >= 3);
    s.semantic[step as usize] = 6;
    s
}

fn write(dir: &std::path::Path, steps: u64, chunk_steps: usize, finish: bool) {
    let mut writer = EpisodeWriter::create(dir, meta(chunk_steps)).expect("create");
    writer.note_instruction(1, "collect wood");
    for step in 0..steps {
        let pixels = [step as u8; FRAME_BYTES];
        let s = state(step);
        if step % 4 == 0 {
            writer.push_oracle(step, &[200 + step as u8; FRAME_BYTES]);
        }
        writer
            .push(StepRow {
                pixels: &pixels,
                state: &s,
                action: (step + 1 < steps).then_some((step % 17) as u8),
                missed: step == 2,
                perturbed: false,
                instruction_id: 1,
                expert_action: (step + 1 < steps).then_some((step * 3 % 17) as u8),
                goal_step: (step >= 2).then_some(step - step % 4),
            })
            .expect("push");
    }
    if finish {
        writer.finish(false).expect("finish");
    }
}

#[test]
fn an_episode_reads_back_as_written_with_its_events() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(dir.path(), 10, 4, true);
    let ep = Episode::load(dir.path()).expect("load");
    assert!(ep.meta.complete);
    assert_eq!(ep.meta.steps, 10);
    assert_eq!(ep.meta.chunks, 3);
    assert_eq!(
        ep.meta.instructions.get(&1).map(String::as_str),
        Some("collect wood")
    );
    assert_eq!(ep.len(), 10);
    assert_eq!(ep.frame[[7, 10, 20, 1]], 7);
    assert_eq!(ep.action[9], -1);
    assert_eq!(ep.action[5], 5);
    assert_eq!(ep.action_missed[2], 1);
    assert_eq!(ep.player_pos[[4, 0]], 36);
    assert_eq!(ep.semantic[[5, 0, 5]], 6);
    assert_eq!(ep.expert_action[5], 15);
    assert_eq!(ep.expert_action[9], -1, "no label on the last frame");
    assert_eq!((ep.goal_step[1], ep.goal_step[6]), (-1, 4));
    assert_eq!(
        ep.oracle_step.to_vec(),
        [0, 4, 8],
        "one oracle frame per 4 steps"
    );
    let events = ep.events();
    assert_eq!(events, vec![(3, "collect_wood", 1), (3, "gain_wood", 1)]);
}

#[test]
fn a_crash_keeps_every_whole_chunk() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Dropped without finish (as when the process dies): 9 steps, chunks of 4.
    write(dir.path(), 9, 4, false);
    let ep = Episode::load(dir.path()).expect("load");
    assert!(!ep.meta.complete);
    assert_eq!(
        ep.len(),
        8,
        "two whole chunks survive, the partial one is not on disk"
    );
}

#[test]
fn a_truncated_chunk_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(dir.path(), 8, 4, true);
    let chunk = dir.path().join("chunk-000001.npz");
    let bytes = std::fs::read(&chunk).expect("read");
    std::fs::write(&chunk, &bytes[..bytes.len() / 2]).expect("truncate");
    let err = Episode::load(dir.path()).expect_err("truncated chunk accepted");
    assert!(matches!(err, ReadError::Chunk { .. }), "{err:?}");
    assert!(err.to_string().contains("chunk-000001.npz"), "{err}");
}

#[test]
fn a_missing_or_corrupt_meta_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(dir.path(), 4, 4, true);
    std::fs::write(dir.path().join("meta.json"), b"{ not json").expect("corrupt");
    let err = Episode::load(dir.path()).expect_err("corrupt meta accepted");
    assert!(err.to_string().contains("meta.json"), "{err}");
}
