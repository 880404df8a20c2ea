//! Seed + actions reproduce identical frames, across two separate processes.

use coi_recording::Episode;
use coi_tests::{deployment, pipeline_lock, run_task};

/// Stock rules (zombies, skeletons, night, hunger) and a seeded random policy: creatures
/// spawn and despawn, which is where stock Crafter is not deterministic.
fn random_task(seed: u64) -> String {
    format!(
        r#"name = "determinism"
seed = {seed}
[rules]
episode_length = 700
[policy]
kind = "random"
[imaginator]
enabled = false
[[instructions]]
text = "collect wood"
"#
    )
}

#[test]
fn two_runs_with_the_same_seed_record_identical_episodes() {
    let _lock = pipeline_lock();
    let mut episodes = Vec::new();
    for i in 0..2 {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = run_task(
            dir.path(),
            &random_task(31),
            &deployment(&format!("det{i}")),
        );
        assert!(run.output.status.success(), "{}", run.stderr());
        episodes.push(Episode::load(&run.recordings()[0]).expect("recording"));
    }
    let (a, b) = (&episodes[0], &episodes[1]);
    assert_eq!(
        a.action_missed.sum(),
        0,
        "a missed deadline would change the actions"
    );
    assert_eq!(a.action, b.action, "the seeded random policy differs");
    assert_eq!(a.len(), b.len());
    assert!(
        a.len() > 100,
        "the episode ended too early to say anything: {}",
        a.len()
    );
    assert_eq!(a.frame, b.frame, "frames differ");
    assert_eq!(a.semantic, b.semantic, "world states differ");
}
