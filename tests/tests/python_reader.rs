//! numpy reads a recording with no custom parser and sees what the Rust reader sees.

use coi_recording::Episode;
use coi_tests::{deployment, expert_task, pipeline_lock, python_json, run_task};

const READ: &str = r#"
import glob, json, sys
import numpy as np
d = sys.argv[1]
meta = json.load(open(d + "/meta.json"))
chunks = [np.load(f) for f in sorted(glob.glob(d + "/chunk-*.npz"))]
step = np.concatenate([c["step"] for c in chunks])
frame = np.concatenate([c["frame"] for c in chunks])
events = [[int(s), meta["event_names"][int(k)]]
          for c in chunks for s, k in zip(c["event_step"], c["event_kind"])]
print(json.dumps({"steps": int(len(step)), "frame_shape": list(frame.shape),
                  "frame_sum": int(frame.astype(np.uint64).sum()), "events": events,
                  "complete": meta["complete"]}))
"#;

#[test]
fn numpy_reads_what_rust_reads() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let run = run_task(
        dir.path(),
        &expert_task("py", 1004, 120, ""),
        &deployment("py"),
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let episode_dir = &run.recordings()[0];
    let rust = Episode::load(episode_dir).expect("rust reader");
    let py = python_json(READ, &[episode_dir]);
    assert_eq!(py["steps"], rust.len());
    assert_eq!(py["frame_shape"], serde_json::json!([121, 64, 64, 3]));
    let rust_sum: u64 = rust.frame.iter().map(|&v| u64::from(v)).sum();
    assert_eq!(py["frame_sum"], rust_sum);
    assert_eq!(py["complete"], true);
    let rust_events: Vec<serde_json::Value> = rust
        .events()
        .iter()
        .map(|(s, name, _)| serde_json::json!([s, name]))
        .collect();
    assert_eq!(py["events"], serde_json::Value::Array(rust_events));
    let names: Vec<&str> = rust.events().iter().map(|e| e.1).collect();
    assert!(
        names.contains(&"collect_wood"),
        "the expert chopped no wood: {names:?}"
    );
}
