//! Helpers for tests that start the real processes: build the binaries once, run task files,
//! read what a run wrote.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, Once};

use coi_protocol::payload::{FRAME_BYTES, WorldState};

/// Folder of the binaries under test (the same profile as the tests).
pub fn bin_dir() -> PathBuf {
    static BUILD: Once = Once::new();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let release = cfg!(not(debug_assertions));
    BUILD.call_once(|| {
        let mut cargo = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        cargo
            .current_dir(&root)
            .args(["build", "--quiet", "--bins"]);
        if release {
            cargo.arg("--release");
        }
        let status = cargo
            .status()
            .expect("running cargo build for the binaries");
        assert!(status.success(), "building the binaries failed");
    });
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    target.join(if release { "release" } else { "debug" })
}

/// World seeds whose explore walks pass lava under stock and evaluation rules (found by search:
/// 6000 and 6001 never came next to any; the tests that use them count the steps beside lava).
pub const LAVA_SEEDS: [u64; 2] = [6029, 6039];

/// Walks the expert's explore on each of [`LAVA_SEEDS`] for up to `steps` steps in `crafter`,
/// calling `each(crafter, pixels, state, action)` with every state and the action the expert
/// takes there, before it is taken.
pub fn walk_past_lava(
    crafter: &coi_env_bridge::Crafter,
    steps: u64,
    mut each: impl FnMut(&coi_env_bridge::Crafter, &[u8; FRAME_BYTES], &WorldState, u8),
) {
    let mut pixels = Box::new([0u8; FRAME_BYTES]);
    // SAFETY: WorldState is plain old data: all-zero bytes are valid.
    let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
    for seed in LAVA_SEEDS {
        crafter.reset(seed, &mut pixels, &mut state).expect("reset");
        let mut expert = coi_expert::Expert::new(coi_expert::ExpertConfig { survival: true });
        expert.set_task(Some(coi_world::Task::Explore), &state);
        for _ in 0..steps {
            let action = expert.decide(&state);
            each(crafter, &pixels, &state, action);
            if crafter
                .step(action, &mut pixels, &mut state)
                .expect("step")
                .done
            {
                break;
            }
        }
    }
}

/// Serialises the tests that start a pipeline: on 2 cores, two at once would measure each
/// other (the isolation test starts its two on purpose).
pub fn pipeline_lock() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A unique deployment name for one test.
pub fn deployment(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

/// What `coi run` did.
#[derive(Debug)]
pub struct Run {
    /// Exit status and output of `coi`.
    pub output: Output,
    /// The run folder (if the run got far enough to make one).
    pub run_dir: Option<PathBuf>,
    /// `summary.json`.
    pub summary: Option<serde_json::Value>,
}

impl Run {
    /// `coi`'s stderr.
    pub fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.output.stderr).into_owned()
    }

    /// The first episode's results.
    pub fn episode(&self, index: usize) -> &serde_json::Value {
        &self.summary.as_ref().expect("summary.json")["episodes"][index]
    }

    /// Asserts that nothing of the run's deployment `name` is left in shared memory: neither
    /// by the run's own account (`summary.json`) nor on disk now.
    pub fn assert_nothing_left(&self, name: &str) {
        let summary = self.summary.as_ref().expect("summary.json");
        assert_eq!(
            summary["leftover_files"],
            serde_json::json!([]),
            "{summary}"
        );
        let files = coi_protocol::Deployment::new(name)
            .expect("name")
            .leftover_files();
        assert!(files.is_empty(), "files left behind: {files:?}");
    }

    /// Recorded episode folders.
    pub fn recordings(&self) -> Vec<PathBuf> {
        coi_recording::list_episodes(&self.run_dir.as_ref().expect("run dir").join("episodes"))
    }
}

/// Writes `toml` as a task file in `dir` and runs it with `coi run` in `deployment`.
pub fn run_task(dir: &Path, toml: &str, deployment: &str) -> Run {
    start_task(&[], dir, toml, deployment).finish()
}

/// A `coi run` in progress; dropped unfinished (a failed assertion), it is killed, so that it
/// does not run on beside the next test.
#[derive(Debug)]
pub struct Started {
    child: Option<Child>,
    out: PathBuf,
}

impl Drop for Started {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Started {
    /// Waits for the run to end and reads what it wrote.
    pub fn finish(mut self) -> Run {
        let child = self.child.take().expect("a run is finished once");
        let output = child.wait_with_output().expect("waiting for coi");
        let (run_dir, summary) = run_folder(&self.out);
        Run {
            output,
            run_dir,
            summary,
        }
    }
}

/// Writes `toml` as a task file in `dir` and starts `coi run` on it in `deployment`, through
/// the command prefix `launch` (e.g. `ip netns exec <ns>`; empty: directly).
pub fn start_task(launch: &[String], dir: &Path, toml: &str, deployment: &str) -> Started {
    let task = dir.join("task.toml");
    std::fs::write(&task, toml).expect("writing the task file");
    let out = dir.join("runs");
    let coi = bin_dir().join("coi");
    let mut command = match launch.split_first() {
        Some((program, args)) => {
            let mut c = Command::new(program);
            c.args(args).arg(&coi);
            c
        }
        None => Command::new(&coi),
    };
    let child = command
        .args(["run", "--quiet", "--deployment", deployment, "--out"])
        .arg(&out)
        .arg(&task)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting coi");
    Started {
        child: Some(child),
        out,
    }
}

/// The run folder under a `coi run --out` folder and its `summary.json`, as far as they exist.
pub fn run_folder(out: &Path) -> (Option<PathBuf>, Option<serde_json::Value>) {
    let run_dir = std::fs::read_dir(out)
        .ok()
        .and_then(|mut entries| entries.next())
        .and_then(Result::ok)
        .map(|e| e.path());
    let summary = run_dir
        .as_ref()
        .and_then(|d| std::fs::read(d.join("summary.json")).ok())
        .and_then(|b| serde_json::from_slice(&b).ok());
    (run_dir, summary)
}

/// A task file with evaluation rules, the expert, the delay imaginator and `extra` appended.
pub fn expert_task(name: &str, seed: u64, episode_length: u32, extra: &str) -> String {
    format!(
        r#"name = "{name}"
seed = {seed}
episodes = 1

[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = {episode_length}

[policy]
kind = "expert"

[[instructions]]
text = "collect wood"
achievement = "collect_wood"
count = 3

[[instructions]]
text = "collect stone"
{extra}"#
    )
}

/// `[[faults]]` tables of a task file: SIGKILL `process` when the env reaches `step`.
pub fn faults(kills: &[(&str, u64)]) -> String {
    fault_tables(kills, false)
}

/// [`faults`] that each also wait for their process to be back from the one before.
pub fn faults_after_recovery(kills: &[(&str, u64)]) -> String {
    fault_tables(kills, true)
}

fn fault_tables(kills: &[(&str, u64)], after_recovery: bool) -> String {
    kills
        .iter()
        .map(|(process, step)| {
            format!(
                "[[faults]]\nprocess = \"{process}\"\nstep = {step}\nafter_recovery = {after_recovery}\n"
            )
        })
        .collect()
}

/// Runs `script` with the project venv's Python (`training/` on its path) and `args`, and
/// parses the JSON it prints.
pub fn python_json(script: &str, args: &[&Path]) -> serde_json::Value {
    let venv = coi_protocol::PythonEnv::locate().expect("the project venv (./setup.sh)");
    let training = Path::new(env!("CARGO_MANIFEST_DIR")).join("../training");
    let out = Command::new(venv.root.join("bin/python"))
        .args(["-c", script])
        .args(args)
        .env("PYTHONPATH", training)
        .output()
        .expect("starting python");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("python printed no JSON")
}
