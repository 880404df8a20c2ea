//! A random instruction schedule: train phrasings only, switching on success or timeout;
//! with `sync_schedule` the same seed repeats the whole run exactly.

use coi_recording::Episode;
use coi_tests::{Run, deployment, pipeline_lock, run_task};
use coi_world::Phrasings;

const TASK: &str = r#"name = "random-schedule"
seed = 1020
episodes = 2
sync_schedule = true
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 400
[policy]
kind = "expert"
perturb = 0.1
[imaginator]
enabled = false
[random_schedule]
timeout = 60
seed = 5
"#;

/// (instruction, succeeded) per segment of an episode.
fn segments(run: &Run, episode: usize) -> Vec<(String, bool)> {
    run.episode(episode)["segments"]
        .as_array()
        .expect("segments")
        .iter()
        .map(|s| {
            let text = s["instruction"].as_str().expect("text").to_string();
            (text, s["steps_to_success"].is_u64())
        })
        .collect()
}

#[test]
fn a_random_schedule_uses_train_phrasings_and_repeats_exactly_for_a_seed() {
    let _lock = pipeline_lock();
    let phrasings = Phrasings::builtin().expect("phrasings");
    let mut schedules = Vec::new();
    let mut recordings = Vec::new();
    for i in 0..2 {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = run_task(dir.path(), TASK, &deployment(&format!("sched{i}")));
        assert!(run.output.status.success(), "{}", run.stderr());
        let per_episode: Vec<_> = (0..2).map(|e| segments(&run, e)).collect();
        for segs in &per_episode {
            assert!(segs.len() >= 4, "too few switches: {segs:?}");
            assert!(
                segs.iter().filter(|s| s.1).count() >= 3,
                "few successes: {segs:?}"
            );
            for (text, _) in segs {
                assert!(
                    phrasings.event_of(text).is_some(),
                    "{text:?} is no phrasing"
                );
                assert!(
                    !phrasings.is_held_out(text),
                    "held-out phrasing {text:?} in collection"
                );
            }
            for pair in segs.windows(2) {
                assert_ne!(
                    phrasings.event_of(&pair[0].0),
                    phrasings.event_of(&pair[1].0)
                );
            }
        }
        assert_ne!(
            per_episode[0], per_episode[1],
            "two episodes drew the same sequence"
        );
        let mut recorded = Vec::new();
        assert_eq!(run.recordings().len(), 2, "both episodes recorded");
        for dir in run.recordings() {
            let rec = Episode::load(&dir).expect("recording");
            assert!(
                rec.meta
                    .instructions
                    .values()
                    .all(|t| !phrasings.is_held_out(t))
            );
            assert_eq!(rec.action_missed.sum(), 0);
            assert!(
                rec.perturbed.iter().any(|&p| p == 1),
                "no perturbed step recorded"
            );
            recorded.push((rec.frame, rec.action, rec.perturbed, rec.instruction_id));
        }
        schedules.push(per_episode);
        recordings.push(recorded);
    }
    assert_eq!(
        schedules[0], schedules[1],
        "the same seed must repeat the schedule"
    );
    assert!(
        recordings[0] == recordings[1],
        "the same seed must record the same episodes"
    );
}
