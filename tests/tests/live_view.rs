//! `coi watch` on a running deployment, seen in a real headless browser (Chromium): the page
//! shows the frames, the imagination in force with the frame it came from, the instruction and
//! the processes; the observer leaves by itself when the deployment ends, so nothing is left.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use coi_tests::{bin_dir, deployment, expert_task, pipeline_lock, run_task};
use serde_json::Value;

/// GET `path` from `addr`: the body.
fn get(addr: &str, path: &str) -> Vec<u8> {
    let mut stream = TcpStream::connect(addr).expect("connecting to coi watch");
    write!(stream, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n").expect("request");
    let mut response = Vec::new();
    stream.read_to_end(&mut response).expect("response");
    let body = response
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header");
    assert!(response.starts_with(b"HTTP/1.1 200") || response.starts_with(b"HTTP/1.0 200"));
    response[body + 4..].to_vec()
}

#[test]
fn the_live_view_shows_a_running_deployment_in_a_browser_and_leaves_with_it() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("live-view");
    // Real-time pacing keeps the deployment running while the browser looks; the delay
    // stand-in "imagines" the frame it was given, so the imagination equals its source frame.
    let extra =
        "[pacing]\nmode = \"real-time\"\nfps = 100\n\n[imaginator]\ndelay_ms = 30\nevery = 20\n";
    let task = expert_task("live-view", 11, 1200, extra);
    let mut watcher = Command::new(bin_dir().join("coi"))
        .args(["watch", &name, "--addr", "127.0.0.1:0"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting coi watch");
    let run = std::thread::scope(|scope| {
        let running = scope.spawn(|| run_task(dir.path(), &task, &name));
        let stderr = watcher.stderr.take().expect("stderr");
        let mut lines = BufReader::new(stderr).lines();
        let announce = lines
            .next()
            .expect("coi watch said nothing")
            .expect("stderr");
        // Read the rest to its end, so that its last words never meet a closed pipe.
        scope.spawn(move || lines.for_each(drop));
        let addr = announce
            .split("http://")
            .nth(1)
            .and_then(|rest| rest.split('/').next())
            .unwrap_or_else(|| panic!("no URL in {announce:?}"))
            .to_string();
        let deadline = Instant::now() + Duration::from_secs(60);
        let state = loop {
            let state: Value = serde_json::from_slice(&get(&addr, "/state.json")).expect("json");
            if state["frames"].as_u64() > Some(100) && !state["imagination_source_step"].is_null() {
                break state;
            }
            assert!(
                Instant::now() < deadline,
                "no frames and imagination: {state}"
            );
            std::thread::sleep(Duration::from_millis(100));
        };
        let instruction = state["instruction"].as_str().unwrap_or_default();
        assert!(
            ["collect wood", "collect stone"].contains(&instruction),
            "{state}"
        );
        assert_eq!(state["goal_producer"], "delay", "{state}");
        let rate = state["actions_per_s"].as_f64().expect("rate");
        assert!(
            (50.0..=150.0).contains(&rate),
            "acting at 100 frames/s: {state}"
        );
        let processes = state["processes"].as_object().expect("processes");
        for p in ["env-bridge", "policy-proc", "imaginator-proc"] {
            assert_eq!(processes[p]["state"], "running", "{state}");
            assert_eq!(processes[p]["restarts"], 0, "{state}");
        }
        let (imagination, source) = (get(&addr, "/imagination.png"), get(&addr, "/source.png"));
        let decoded = image::load_from_memory(&imagination).expect("a PNG imagination");
        assert_eq!((decoded.width(), decoded.height()), (64, 64));
        // Fetched one after the other, a newer imagination may come in between: then again.
        let same =
            imagination == source || get(&addr, "/imagination.png") == get(&addr, "/source.png");
        assert!(
            same,
            "the delay stand-in's imagination is not the frame it came from"
        );

        let shot = dir.path().join("live-view.png");
        let browser = Command::new("chromium")
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--window-size=900,620",
                "--virtual-time-budget=2000",
            ])
            .arg(format!("--screenshot={}", shot.display()))
            .arg(format!("http://{addr}/"))
            .output()
            .expect("starting chromium (the test suite installs it)");
        assert!(
            browser.status.success(),
            "{}",
            String::from_utf8_lossy(&browser.stderr)
        );
        let page = image::open(&shot).expect("the screenshot").to_rgb8();
        assert_eq!(page.dimensions(), (900, 620));
        // The page draws three 256-px game frames: far more colours than text on a background.
        let colours: std::collections::BTreeSet<_> = page.pixels().map(|p| p.0).collect();
        assert!(
            colours.len() > 200,
            "{} colours: the frames are not drawn",
            colours.len()
        );
        if let Some(out) = std::env::var_os("COI_LIVE_VIEW_SHOT") {
            std::fs::copy(&shot, out).expect("copying the screenshot");
        }
        running.join().expect("the run")
    });
    assert!(run.output.status.success(), "{}", run.stderr());
    // The observer leaves with the deployment (its node gone before the supervisor cleans up).
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(status) = watcher.try_wait().expect("waiting for coi watch") {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "coi watch outlived the deployment"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "coi watch: {status}");
    // (Missed real-time deadlines are not asserted: Chromium's start takes both cores for a
    // moment. What the observer costs the pipeline is measured by `coi bench`.)
    assert_eq!(run.episode(0)["steps"], 1200, "{}", run.episode(0));
    run.assert_nothing_left(&name);
}
