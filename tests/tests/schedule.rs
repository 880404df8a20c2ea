//! A random instruction schedule: train phrasings only, switching on success or timeout,
//! the same sequence for the same seed.

use coi_policy::Phrasings;
use coi_recording::Episode;
use coi_tests::{deployment, pipeline_lock, run_task};

const TASK: &str = r#"name = "random-schedule"
seed = 1020
episodes = 2
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 400
[policy]
kind = "expert"
[imaginator]
enabled = false
[random_schedule]
timeout = 60
seed = 5
"#;

fn segments(run: &coi_tests::Run, episode: usize) -> Vec<(String, bool)> {
    run.episode(episode)["segments"]
        .as_array()
        .expect("segments")
        .iter()
        .map(|s| {
            (
                s["instruction"].as_str().expect("text").to_string(),
                s["steps_to_success"].is_u64(),
            )
        })
        .collect()
}

#[test]
fn a_random_schedule_uses_train_phrasings_and_repeats_for_a_seed() {
    let _lock = pipeline_lock();
    let phrasings = Phrasings::builtin().expect("phrasings");
    let mut sequences = Vec::new();
    for i in 0..2 {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = run_task(dir.path(), TASK, &deployment(&format!("sched{i}")));
        assert!(run.output.status.success(), "{}", run.stderr());
        let mut per_run = Vec::new();
        for episode in 0..2 {
            let segs = segments(&run, episode);
            assert!(segs.len() >= 4, "too few switches: {segs:?}");
            for (text, _) in &segs {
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
            assert!(
                segs.iter().filter(|s| s.1).count() >= 3,
                "few successes: {segs:?}"
            );
            per_run.push(segs);
        }
        assert_ne!(
            per_run[0], per_run[1],
            "two episodes drew the same sequence"
        );
        for dir in run.recordings() {
            let meta = Episode::load(&dir).expect("recording").meta;
            assert!(
                meta.instructions
                    .values()
                    .all(|t| !phrasings.is_held_out(t))
            );
        }
        sequences.push(per_run);
    }
    // The draws repeat for a seed. (When each switch happens depends on when the supervisor
    // sees the success, so the lengths of the sequences may differ.)
    for episode in 0..2 {
        let (a, b) = (&sequences[0][episode], &sequences[1][episode]);
        let n = a.len().min(b.len());
        let texts = |s: &[(String, bool)]| s.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
        assert_eq!(
            texts(&a[..n]),
            texts(&b[..n]),
            "the same seed must draw the same instructions"
        );
    }
}
