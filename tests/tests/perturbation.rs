//! Perturbed steps are recorded as such, and the expert recovers from them.

use coi_recording::Episode;
use coi_tests::{deployment, pipeline_lock, run_task};

#[test]
fn perturbed_steps_are_recorded_and_the_expert_still_succeeds() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let task = r#"name = "perturb"
seed = 1010
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 600
[policy]
kind = "expert"
perturb = 0.2
[imaginator]
enabled = false
[[instructions]]
text = "collect wood"
"#;
    let run = run_task(dir.path(), task, &deployment("perturb"));
    assert!(run.output.status.success(), "{}", run.stderr());
    let rec = Episode::load(&run.recordings()[0]).expect("recording");
    assert_eq!(rec.action_missed.sum(), 0);
    let share =
        f64::from(rec.perturbed.iter().map(|&p| u32::from(p)).sum::<u32>()) / rec.len() as f64;
    assert!((0.12..0.28).contains(&share), "perturbed share {share}");
    let wood = run.episode(0)["segments"][0]["units"]
        .as_f64()
        .expect("units");
    assert!(
        wood >= 10.0,
        "the expert collected only {wood} wood while perturbed"
    );
}
