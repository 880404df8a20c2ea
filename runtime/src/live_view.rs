//! `coi watch`: a live view of a running deployment in the browser.
//!
//! It joins the deployment as a read-only observer (receivers only, on services the deployment
//! created: it never creates one, never publishes and never holds a sample, so the pipeline does
//! not wait for it; a slow observer only loses the oldest samples of its own buffers). It wakes
//! on a tick and on statuses, not on every frame, so it takes no CPU from the acting path at the
//! pipeline's rate: rates come from the processes' own counters. It serves
//! one local page: the current frame, the imagination in force and the frame it was imagined
//! from, the instruction, the goal's age in frames, acting and imagination rates, and each
//! process's state and restarts (a new pid under the same role).

use std::collections::{BTreeMap, VecDeque};
use std::io::Cursor;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use coi_protocol::payload::{
    FRAME_BYTES, FRAME_HEIGHT, FRAME_WIDTH, Frame, Goal, GoalProducer, Imagination, Instruction,
    ProcessKind, ProcessState, Status,
};
use coi_protocol::{Deployment, PortError, Receiver, Role, Wake, Worker};
use parking_lot::Mutex;
use serde::Serialize;

use crate::error::RunError;

/// How often the observer takes the newest samples: up to a frame buffer (4) per tick keeps every
/// frame of a deployment paced up to 130 frames/s, so the frame an imagination was made from is
/// at hand; faster (lockstep) it keeps every few.
const TICK: Duration = Duration::from_millis(30);
/// Frames kept to find the one an imagination was made from.
const RECENT_FRAMES: usize = 64;
/// How long to wait for the deployment's services to exist.
const OPEN_TIMEOUT: Duration = Duration::from_secs(30);
/// How long the frames may have no publisher before the deployment counts as gone (env-bridge
/// restarts within the supervisor's backoff, well under this).
const GONE_AFTER: Duration = Duration::from_secs(2);

type Pixels = Box<[u8; FRAME_BYTES]>;

/// One process as its statuses show it.
#[derive(Debug, Clone, Serialize)]
struct ProcessView {
    pid: u32,
    state: &'static str,
    /// Times its pid changed: each is a restart.
    restarts: u32,
    frames: u64,
    outputs: u64,
    message: String,
    #[serde(skip)]
    seen: Option<Instant>,
    seconds_since_status: f64,
}

/// What the page shows, as `/state.json` serves it.
#[derive(Debug, Default, Serialize)]
struct ViewState {
    deployment: String,
    episode: u64,
    step: u64,
    frames: u64,
    instruction: Option<String>,
    goal_producer: Option<&'static str>,
    goal_dim: u32,
    /// Frames between the goal's source frame and the newest frame, in this episode.
    goal_age_frames: Option<u64>,
    imagination_source_step: Option<u64>,
    imagination_ms: Option<f64>,
    actions_per_s: f64,
    goals_per_s: f64,
    processes: BTreeMap<&'static str, ProcessView>,
    #[serde(skip)]
    frame: Option<Pixels>,
    #[serde(skip)]
    imagination: Option<Pixels>,
    #[serde(skip)]
    source: Option<Pixels>,
}

struct Ports {
    _node: coi_protocol::iceoryx2::prelude::Node<coi_protocol::iceoryx2::prelude::ipc::Service>,
    frames: Receiver<Frame>,
    imaginations: Receiver<Imagination>,
    goals: Receiver<Goal>,
    instructions: Receiver<Instruction>,
    statuses: Receiver<Status>,
}

impl Ports {
    fn open(deployment: &Deployment) -> Result<Self, RunError> {
        let node = deployment.node(Role::Observer)?;
        Ok(Self {
            frames: deployment.observer(&node, 4)?,
            imaginations: deployment.observer(&node, 2)?,
            goals: deployment.observer(&node, 2)?,
            instructions: deployment.observer(&node, 4)?,
            statuses: deployment.observer(&node, 16)?,
            _node: node,
        })
    }

    /// Waits until the deployment has made its services.
    fn open_when_there(deployment: &Deployment) -> Result<Self, RunError> {
        let deadline = Instant::now() + OPEN_TIMEOUT;
        loop {
            match Self::open(deployment) {
                Ok(ports) => return Ok(ports),
                Err(e) if Instant::now() >= deadline => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }
}

/// Serves the live view of `deployment` on `addr` until the deployment ends (env-bridge reports
/// its episodes done, or its frames lose their publisher) or a termination signal; prints the
/// URL. Leaving with the deployment lets its supervisor remove every shared file.
pub fn watch(deployment: &str, addr: SocketAddr) -> Result<(), RunError> {
    let server = tiny_http::Server::http(addr).map_err(|e| RunError::Serve(addr, e.to_string()))?;
    let url = server
        .server_addr()
        .to_ip()
        .map_or_else(|| addr.to_string(), |a| a.to_string());
    let state = Arc::new(Mutex::new(ViewState {
        deployment: deployment.to_string(),
        ..ViewState::default()
    }));
    let served = Arc::clone(&state);
    std::thread::spawn(move || {
        for request in server.incoming_requests() {
            // A browser that went away mid-answer is no failure of the view.
            let _ = answer(request, &served);
        }
    });
    let dep = Deployment::new(deployment)?;
    let ports = Ports::open_when_there(&dep)?;
    eprintln!("coi watch: http://{url}/ shows deployment {deployment:?} (Ctrl-C ends)");
    let mut observer = Observer::default();
    let inputs: [&dyn coi_protocol::Wakes; 1] = [&ports.statuses];
    // Until env-bridge has published, a deployment still starting is not one that ended.
    let (mut published, mut unpublished_since) = (false, None);
    Worker::ticking(TICK)?.drive(&inputs, |worker| {
        loop {
            observer.take(&ports, &state)?;
            if ports.frames.publishers() > 0 {
                (published, unpublished_since) = (true, None);
            } else if published
                && unpublished_since.get_or_insert_with(Instant::now).elapsed() >= GONE_AFTER
            {
                observer.ended = true;
            }
            if observer.ended {
                eprintln!("coi watch: deployment {deployment:?} ended");
                return Ok::<(), RunError>(());
            }
            if worker.wait_next()? == Wake::Stop {
                return Ok(());
            }
        }
    })
}

/// What the observer keeps between wake-ups.
#[derive(Default)]
struct Observer {
    recent: VecDeque<(u64, u64, Pixels)>,
    instructions: BTreeMap<u32, String>,
    /// Per process, its newest (outputs, sent_ns): the rates are what its counters moved.
    counted: BTreeMap<&'static str, (u64, u64)>,
    goal_source: Option<(u64, u64)>,
    /// env-bridge said its episodes are done.
    ended: bool,
}

impl Observer {
    fn take(&mut self, ports: &Ports, state: &Mutex<ViewState>) -> Result<(), PortError> {
        let now = Instant::now();
        let mut view = state.lock();
        ports.instructions.drain_events()?;
        while let Some(ins) = ports.instructions.receive()? {
            if let Ok(text) = ins.text() {
                self.instructions.insert(ins.id, text.to_string());
            }
        }
        ports.frames.drain_events()?;
        while let Some(frame) = ports.frames.receive()? {
            if self.recent.len() == RECENT_FRAMES {
                self.recent.pop_front();
            }
            self.recent
                .push_back((frame.episode, frame.step, Box::new(frame.pixels)));
            view.frames += 1;
            (view.episode, view.step) = (frame.episode, frame.step);
            view.frame = Some(Box::new(frame.pixels));
            if let Some(text) = self.instructions.get(&frame.instruction_id) {
                view.instruction = Some(text.clone());
            }
        }
        ports.goals.drain_events()?;
        while let Some(goal) = ports.goals.receive()? {
            self.goal_source = Some((goal.source_episode, goal.source_step));
            view.goal_producer = GoalProducer::from_u32(goal.producer).map(GoalProducer::name);
            view.goal_dim = goal.dim;
        }
        ports.imaginations.drain_events()?;
        while let Some(im) = ports.imaginations.receive()? {
            view.imagination = Some(Box::new(im.pixels));
            view.imagination_source_step = Some(im.source_step);
            view.imagination_ms = Some(im.finished_ns.saturating_sub(im.started_ns) as f64 / 1e6);
            view.source = self
                .recent
                .iter()
                .find(|(e, s, _)| (*e, *s) == (im.source_episode, im.source_step))
                .map(|(_, _, p)| p.clone());
        }
        ports.statuses.drain_events()?;
        while let Some(status) = ports.statuses.receive()? {
            let Some(kind) = ProcessKind::from_u32(status.process) else {
                continue;
            };
            let entry = view.processes.entry(kind.name()).or_insert(ProcessView {
                pid: status.pid,
                state: "",
                restarts: 0,
                frames: 0,
                outputs: 0,
                message: String::new(),
                seen: None,
                seconds_since_status: 0.0,
            });
            if entry.pid != status.pid {
                entry.restarts += 1;
                entry.pid = status.pid;
            }
            let state = ProcessState::from_u32(status.state);
            entry.state = state.map_or("?", ProcessState::name);
            self.ended |= kind == ProcessKind::EnvBridge && state == Some(ProcessState::Finished);
            (entry.frames, entry.outputs) = (status.frames, status.outputs);
            entry.message = status.message();
            entry.seen = Some(now);
            let (outputs, sent) = (status.outputs, status.sent_ns);
            if let Some((before, then)) = self.counted.insert(kind.name(), (outputs, sent))
                && sent > then
                && outputs >= before
            {
                let per_s = (outputs - before) as f64 / ((sent - then) as f64 / 1e9);
                match kind {
                    ProcessKind::Policy => view.actions_per_s = per_s,
                    ProcessKind::Imaginator => view.goals_per_s = per_s,
                    ProcessKind::EnvBridge | ProcessKind::Link | ProcessKind::RemoteLink => {}
                }
            }
        }
        for p in view.processes.values_mut() {
            p.seconds_since_status = p.seen.map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        }
        view.goal_age_frames = self
            .goal_source
            .filter(|(episode, _)| *episode == view.episode)
            .map(|(_, step)| view.step.saturating_sub(step));
        Ok(())
    }
}

fn png(pixels: &[u8; FRAME_BYTES]) -> Option<Vec<u8>> {
    let image =
        image::RgbImage::from_raw(FRAME_WIDTH as u32, FRAME_HEIGHT as u32, pixels.to_vec())?;
    let mut out = Cursor::new(Vec::new());
    image.write_to(&mut out, image::ImageFormat::Png).ok()?;
    Some(out.into_inner())
}

fn answer(request: tiny_http::Request, state: &Mutex<ViewState>) -> std::io::Result<()> {
    let header = |value: &str| {
        tiny_http::Header::from_bytes("Content-Type", value)
            .map_err(|()| std::io::Error::new(std::io::ErrorKind::InvalidInput, "bad header"))
    };
    let path = request.url().split('?').next().unwrap_or("/").to_string();
    // Copied out under the lock, encoded after it: the observer never waits for a browser.
    let image = |pick: fn(&ViewState) -> &Option<Pixels>| {
        let pixels = pick(&state.lock()).clone();
        pixels.as_deref().and_then(png)
    };
    let (body, kind) = match path.as_str() {
        "/" => (Some(PAGE.as_bytes().to_vec()), "text/html; charset=utf-8"),
        "/state.json" => (serde_json::to_vec(&*state.lock()).ok(), "application/json"),
        "/frame.png" => (image(|v| &v.frame), "image/png"),
        "/imagination.png" => (image(|v| &v.imagination), "image/png"),
        "/source.png" => (image(|v| &v.source), "image/png"),
        _ => (None, ""),
    };
    // No such page, or no such image yet.
    let Some(body) = body else {
        return request.respond(tiny_http::Response::empty(404));
    };
    request.respond(tiny_http::Response::from_data(body).with_header(header(kind)?))
}

const PAGE: &str = include_str!("live_view.html");
