//! Crafter missing from the Python environment gives a clear error naming the setup command.

use std::process::Command;

use coi_tests::{bin_dir, deployment};

fn empty_venv(dir: &std::path::Path) -> std::path::PathBuf {
    let venv = dir.join("venv");
    let status = Command::new("python3")
        .args(["-m", "venv", "--without-pip"])
        .arg(&venv)
        .status()
        .expect("python3 -m venv");
    assert!(status.success());
    venv
}

#[test]
fn env_bridge_without_crafter_names_the_setup_command() {
    let dir = tempfile::tempdir().expect("tempdir");
    let venv = empty_venv(dir.path());
    let name = deployment("no-crafter");
    let out = Command::new(bin_dir().join("env-bridge"))
        .env("COI_VENV", &venv)
        .env("COI_DEPLOYMENT", &name)
        .output()
        .expect("env-bridge");
    // Started alone, the bridge opened its ports before it failed: no supervisor releases
    // the deployment, so the test does.
    let d = coi_protocol::Deployment::new(&name).expect("name");
    assert!(
        d.release().expect("release"),
        "the bridge's node outlived it"
    );
    assert_eq!(d.leftover_files(), Vec::<std::path::PathBuf>::new());
    assert_eq!(
        out.status.code(),
        Some(i32::from(coi_protocol::exit::EXIT_SETUP))
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("Crafter is not installed"), "{stderr}");
    assert!(stderr.contains(coi_protocol::SETUP_COMMAND), "{stderr}");
}

#[test]
fn coi_run_without_crafter_fails_once_with_the_setup_command() {
    let dir = tempfile::tempdir().expect("tempdir");
    let venv = empty_venv(dir.path());
    let task = "name = \"no-crafter\"\n[[instructions]]\ntext = \"collect wood\"\n";
    std::fs::write(dir.path().join("task.toml"), task).expect("write");
    let out = Command::new(bin_dir().join("coi"))
        .env("COI_VENV", &venv)
        .args([
            "run",
            "--quiet",
            "--deployment",
            &deployment("no-crafter-run"),
            "--out",
        ])
        .arg(dir.path().join("runs"))
        .arg(dir.path().join("task.toml"))
        .output()
        .expect("coi");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not retried"), "{stderr}");
    assert!(stderr.contains(coi_protocol::SETUP_COMMAND), "{stderr}");
    // Once: the supervisor appends every start's output to the process log, so a retried
    // start would leave the error there twice.
    let runs: Vec<_> = std::fs::read_dir(dir.path().join("runs"))
        .expect("runs")
        .map(|e| e.expect("entry").path())
        .collect();
    assert_eq!(runs.len(), 1, "{runs:?}");
    let log = std::fs::read_to_string(runs[0].join("logs/env-bridge.log")).expect("log");
    assert_eq!(
        log.matches("Crafter is not installed").count(),
        1,
        "env-bridge started more than once:\n{log}"
    );
}
