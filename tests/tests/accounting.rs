//! A supervisor that frames and actions do not wake (nothing in the task is keyed to a frame)
//! reads them in batches, and still counts every one of them in the episode it belongs to.

use coi_tests::{deployment, pipeline_lock, run_task};

#[test]
fn every_frame_and_action_is_counted_in_its_episode_when_read_in_batches() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    // The expert acts at full lockstep speed (thousands of frames/s): the most frames and
    // actions between two reads, and three episode boundaries inside a batch.
    let task = r#"name = "accounting"
seed = 3100
episodes = 3
record = false

[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 400

[policy]
kind = "expert"

[imaginator]
enabled = false

[[instructions]]
text = "collect wood"
"#;
    let run = run_task(dir.path(), task, &deployment("accounting"));
    assert!(run.output.status.success(), "{}", run.stderr());
    for index in 0..3 {
        let ep = run.episode(index);
        let steps = ep["steps"].as_u64().expect("steps");
        assert!(steps > 0, "{ep}");
        assert_eq!(ep["frames_seen"].as_u64(), Some(steps + 1), "{ep}");
        assert_eq!(ep["actions"].as_u64(), Some(steps), "{ep}");
    }
}
