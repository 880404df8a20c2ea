//! The env loop.

use std::time::{Duration, Instant};

use coi_protocol::clock::monotonic_ns;
use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::iceoryx2::sample_mut::SampleMut;
use coi_protocol::payload::actions::{MOVES, NOOP};
use coi_protocol::payload::{
    Action, FRAME_BYTES, Frame, NO_GOAL, NUM_ACTIONS, OracleFrame, ProcessKind, ProcessState, Tick,
    WorldState, semantic,
};
use coi_protocol::{
    Counters, Deployment, FRAME_DUE, Heartbeat, InstructionInbox, PortError, Receiver, Role,
    Sender, WaitError, Wake, WakeNotifier, Worker,
};
use coi_recording::{EpisodeMeta, EpisodeWriter, StepRow, WriteError};
use serde::{Deserialize, Serialize};

use crate::crafter::{Crafter, CrafterError};
use crate::oracle::{look_ahead, oracle_expert};
use coi_expert::Expert;
use coi_protocol::config::EnvBridgeConfig;
use coi_world::Pacing;

/// How long a supervised env waits for the first instruction (the supervisor publishes it
/// before it starts any process, so this only guards against a missing supervisor).
const FIRST_INSTRUCTION_TIMEOUT: Duration = Duration::from_secs(30);
const FIRST_INSTRUCTION_POLL: Duration = Duration::from_millis(20);

/// Whether `action` moves the player onto lava (Crafter lets it, and the player dies).
fn steps_onto_lava(state: &WorldState, action: u8) -> bool {
    MOVES
        .iter()
        .any(|&(a, dx, dy)| a == action && state.around(dx, dy) == semantic::LAVA)
}

/// Why the loop stopped early.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Crafter failed.
    #[error(transparent)]
    Crafter(#[from] CrafterError),
    /// A port failed.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The recorder failed.
    #[error(transparent)]
    Record(#[from] WriteError),
    /// The wake-up loop failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// `await_supervisor` and no instruction came.
    #[error("no instruction from the supervisor within {0:?}")]
    NoInstruction(Duration),
}

/// What a finished (or stopped) run did.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Episodes completed.
    pub episodes: u64,
    /// Frames sent.
    pub frames: u64,
    /// Frames whose action missed the deadline.
    pub misses: u64,
    /// Steps that went on without the supervisor's tick (`await_supervisor` only).
    pub missed_ticks: u64,
    /// Moves onto lava replaced by the expert's label (`guard_lava` only).
    #[serde(default)]
    pub guarded: u64,
    /// True if a termination signal stopped the run.
    pub interrupted: bool,
}

/// The bridge's ports.
#[derive(Debug)]
pub struct BridgePorts {
    _node: Node<ipc::Service>,
    frames: Sender<Frame>,
    states: Sender<WorldState>,
    actions: Receiver<Action>,
    ticks: Receiver<Tick>,
    instructions: InstructionInbox,
    heartbeat: Heartbeat,
    oracle: Option<Sender<OracleFrame>>,
    /// Wakes the imaginator for its due frames (with `frame_due_every`).
    due: Option<WakeNotifier>,
}

impl BridgePorts {
    /// Opens the bridge's node and ports in `deployment`: the oracle's only with `oracle`, the
    /// due frames' wake-up only with `frame_due_every`.
    pub fn open(
        deployment: &Deployment,
        config: &EnvBridgeConfig,
    ) -> Result<Self, coi_protocol::DeploymentError> {
        let node = deployment.node(Role::Process(ProcessKind::EnvBridge))?;
        Ok(Self {
            oracle: if config.oracle.is_some() {
                Some(deployment.sender(&node)?)
            } else {
                None
            },
            due: if config.frame_due_every > 0 {
                Some(deployment.wake_notifier::<Frame>(&node, FRAME_DUE)?)
            } else {
                None
            },
            frames: deployment.sender(&node)?,
            states: deployment.sender(&node)?,
            actions: deployment.receiver(&node, 8)?,
            ticks: deployment.receiver(&node, 8)?,
            instructions: InstructionInbox::new(deployment.receiver(&node, 4)?),
            heartbeat: Heartbeat::new(deployment.sender(&node)?, ProcessKind::EnvBridge),
            _node: node,
        })
    }

    /// The heartbeat, for reports before [`run`] starts (a slow start).
    pub fn heartbeat(&self) -> &Heartbeat {
        &self.heartbeat
    }
}

struct Loop<'a> {
    ports: &'a BridgePorts,
    config: &'a EnvBridgeConfig,
    crafter: &'a Crafter,
    /// The expert behind the oracle's look-aheads and the labels: one instance, so a label
    /// and a goal frame follow the same committed targets (two would pick apart).
    oracle_expert: Expert,
    summary: RunSummary,
    instruction_id: u32,
    episode: u64,
    step: u64,
}

/// The policy's answer to one frame, as the recorder keeps it.
#[derive(Debug, Clone, Copy)]
struct Answer {
    action: u8,
    perturbed: bool,
    goal_step: Option<u64>,
}

impl Answer {
    fn of(a: &Action) -> Self {
        Self {
            action: sanitize(a.action),
            perturbed: a.flags & Action::PERTURBED != 0,
            goal_step: (a.goal_step != NO_GOAL).then_some(a.goal_step),
        }
    }
}

/// How an episode ended.
enum EpisodeEnd {
    Done,
    Stopped,
}

/// Runs `config.episodes` episodes through `crafter` on `ports`.
pub fn run(
    ports: &BridgePorts,
    crafter: &Crafter,
    config: &EnvBridgeConfig,
) -> Result<RunSummary, BridgeError> {
    let mut lp = Loop {
        ports,
        config,
        crafter,
        oracle_expert: oracle_expert(),
        summary: RunSummary::default(),
        instruction_id: 0,
        episode: 0,
        step: 0,
    };
    let result = lp.run_all();
    let state = match &result {
        Ok(()) => ProcessState::Finished,
        Err(_) => ProcessState::Failed,
    };
    let message = match &result {
        Ok(()) if lp.summary.interrupted => "stopped by signal".to_string(),
        Ok(()) => format!("{} episodes done", lp.summary.episodes),
        Err(e) => e.to_string(),
    };
    lp.heartbeat(state, &message)?;
    result.map(|()| lp.summary)
}

impl Loop<'_> {
    fn run_all(&mut self) -> Result<(), BridgeError> {
        let ports = self.ports;
        let inputs: [&dyn coi_protocol::Wakes; 3] =
            [&ports.actions, &ports.ticks, ports.instructions.receiver()];
        Worker::new()?.drive(&inputs, |worker| self.run_episodes(worker))
    }

    fn run_episodes(&mut self, worker: &Worker) -> Result<(), BridgeError> {
        self.receive_instructions()?;
        if self.config.await_supervisor && !self.await_first_instruction(worker)? {
            self.summary.interrupted = true;
            return Ok(());
        }
        for episode in self.config.first_episode..self.config.episodes {
            self.episode = episode;
            if let EpisodeEnd::Stopped = self.run_episode(worker)? {
                self.summary.interrupted = true;
                return Ok(());
            }
            self.summary.episodes += 1;
        }
        Ok(())
    }

    fn run_episode(&mut self, worker: &Worker) -> Result<EpisodeEnd, BridgeError> {
        let seed = self.config.seed + self.episode;
        self.oracle_expert.begin_episode();
        let mut writer = match &self.config.record_dir {
            Some(dir) => Some(EpisodeWriter::create(
                &fresh_dir(dir, &format!("ep-{:05}-seed-{seed}", self.episode)),
                EpisodeMeta {
                    format: EpisodeMeta::FORMAT,
                    episode: self.episode,
                    seed,
                    rules: serde_json::to_value(&self.config.rules).unwrap_or_default(),
                    chunk_steps: self.config.chunk_steps,
                    steps: 0,
                    chunks: 0,
                    instructions: Default::default(),
                    event_names: Vec::new(),
                    complete: false,
                    died: false,
                },
            )?),
            None => None,
        };
        let mut sent: Box<Frame> = boxed_frame();
        let mut state: Box<WorldState> = boxed_state();
        let mut frame = self.ports.frames.loan()?;
        let mut world = self.ports.states.loan()?;
        self.generate_world(seed, &mut frame.payload_mut().pixels, world.payload_mut())?;
        let mut flags = Frame::EPISODE_START;
        self.step = 0;
        let mut next_tick = Instant::now();
        let mut noted = 0;
        loop {
            self.stamp(frame.payload_mut(), world.payload_mut(), flags, seed);
            let rendered_under = self.instruction_id;
            *sent = *frame.payload_mut();
            *state = *world.payload_mut();
            let end = flags & Frame::EPISODE_END != 0;
            // Before the look-ahead: the label is the first step of the oracle's rollout. With
            // the oracle on, its expert always follows the real trajectory this way, so the
            // goals of an evaluation are made as those of DAgger (and labelled for free).
            let expert_action = if (self.config.labels || self.config.oracle.is_some()) && !end {
                self.label(&state, rendered_under)
            } else {
                None
            };
            if let Some(oracle) = self.config.oracle
                && self.step.is_multiple_of(oracle.every.max(1))
                && flags & Frame::EPISODE_END == 0
            {
                // Before the frame goes out, so a goal producer woken by it finds its oracle.
                self.publish_oracle(frame.payload_mut(), &state, oracle.horizon, writer.as_mut())?;
            }
            if let Some(w) = writer.as_mut()
                && noted != self.instruction_id
                && let Some((id, text)) = self.ports.instructions.current()
            {
                w.note_instruction(id, &text);
                noted = id;
            }
            if end {
                // The recording is finished before its end frame goes out: once the session
                // has seen the end, a restart goes on with the next episode and never needs
                // this one again.
                if let Some(mut w) = writer.take() {
                    w.push(StepRow {
                        pixels: &sent.pixels,
                        state: &state,
                        action: None,
                        missed: false,
                        perturbed: false,
                        instruction_id: rendered_under,
                        expert_action,
                        goal_step: None,
                    })?;
                    w.finish(flags & Frame::PLAYER_DIED != 0)?;
                }
                self.send_frame(frame, world, flags)?;
                if self.config.await_supervisor
                    && let Pacing::Lockstep { deadline_ms } = self.config.pacing
                {
                    // The next episode's first instruction comes before this tick.
                    let deadline = Instant::now() + Duration::from_millis(deadline_ms);
                    if self.await_answer(worker, deadline, false)?.is_none() {
                        return Ok(EpisodeEnd::Stopped);
                    }
                }
                return Ok(EpisodeEnd::Done);
            }
            self.send_frame(frame, world, flags)?;
            let answer = match self.config.pacing {
                Pacing::Lockstep { deadline_ms } => {
                    let deadline = Instant::now() + Duration::from_millis(deadline_ms);
                    self.await_answer(worker, deadline, true)?
                }
                Pacing::RealTime { .. } => {
                    next_tick += self.config.pacing.period().unwrap_or_default();
                    self.await_tick(worker, next_tick)?
                }
            };
            let (answer, missed) = match answer {
                Some(Some(a)) => (a, false),
                Some(None) => (
                    Answer {
                        action: NOOP,
                        perturbed: false,
                        goal_step: None,
                    },
                    true,
                ),
                None => return Ok(EpisodeEnd::Stopped),
            };
            self.summary.misses += u64::from(missed);
            let mut answer = answer;
            if self.config.guard_lava
                && let Some(label) = expert_action
                && steps_onto_lava(&state, answer.action)
            {
                answer.action = label;
                self.summary.guarded += 1;
            }
            if let Some(w) = writer.as_mut() {
                w.push(StepRow {
                    pixels: &sent.pixels,
                    state: &state,
                    action: Some(answer.action),
                    missed,
                    perturbed: answer.perturbed,
                    instruction_id: rendered_under,
                    expert_action,
                    goal_step: answer.goal_step,
                })?;
            }
            let action = answer.action;
            frame = self.ports.frames.loan()?;
            world = self.ports.states.loan()?;
            let outcome =
                self.crafter
                    .step(action, &mut frame.payload_mut().pixels, world.payload_mut())?;
            self.step += 1;
            flags = 0;
            if outcome.done {
                flags |= Frame::EPISODE_END;
            }
            if outcome.dead {
                flags |= Frame::PLAYER_DIED;
            }
        }
    }

    fn stamp(&self, f: &mut Frame, w: &mut WorldState, flags: u32, seed: u64) {
        w.episode = self.episode;
        w.step = self.step;
        w.dead = u8::from(flags & Frame::PLAYER_DIED != 0);
        f.episode = self.episode;
        f.step = self.step;
        f.seed = seed;
        f.rendered_ns = monotonic_ns();
        f.flags = flags;
        f.instruction_id = self.instruction_id;
    }

    /// The label expert's action for this state under instruction `instruction_id`; `None`
    /// where no instruction is in force yet or the expert cannot act (no label to give).
    fn label(&mut self, state: &WorldState, instruction_id: u32) -> Option<u8> {
        if instruction_id == 0 {
            return None;
        }
        let (id, text) = self.ports.instructions.for_frame(instruction_id)?;
        self.oracle_expert.follow(Some((id, text.as_str())), state);
        Some(self.oracle_expert.decide(state))
    }

    fn publish_oracle(
        &mut self,
        frame: &Frame,
        state: &WorldState,
        horizon: u64,
        writer: Option<&mut EpisodeWriter>,
    ) -> Result<(), BridgeError> {
        let Some(port) = &self.ports.oracle else {
            return Ok(());
        };
        let instruction = self.ports.instructions.for_frame(self.instruction_id);
        let mut sample = port.loan()?;
        let out = sample.payload_mut();
        out.steps = look_ahead(
            self.crafter,
            &mut self.oracle_expert,
            frame,
            state,
            instruction.as_ref().map(|(id, t)| (*id, t.as_str())),
            horizon,
            &mut out.pixels,
        )?;
        out.source_episode = self.episode;
        out.source_step = self.step;
        out.instruction_id = self.instruction_id;
        out.reserved = 0;
        if let Some(w) = writer {
            w.push_oracle(self.step, &out.pixels);
        }
        port.send(sample)?;
        Ok(())
    }

    fn send_frame(
        &mut self,
        mut frame: SampleMut<ipc::Service, Frame, ()>,
        world: SampleMut<ipc::Service, WorldState, ()>,
        flags: u32,
    ) -> Result<(), BridgeError> {
        let end = flags & Frame::EPISODE_END != 0;
        if end {
            // Before the end frame: a session that closes the episode on that frame has its
            // missed actions (counted in the status) already.
            self.heartbeat(ProcessState::Running, "")?;
        }
        // The state goes first: a policy woken by the frame finds the state already there.
        self.ports.states.send(world)?;
        frame.payload_mut().sent_ns = monotonic_ns();
        let step = frame.payload_mut().step;
        self.ports.frames.send(frame)?;
        if let Some(due) = &self.ports.due
            && is_due(step, flags, self.config.frame_due_every)
        {
            due.notify()?;
        }
        self.summary.frames += 1;
        if !end && self.ports.heartbeat.due() {
            self.heartbeat(ProcessState::Running, "")?;
        }
        Ok(())
    }

    /// Waits for the action answering the current frame (unless `need_action` is false) and,
    /// with `await_supervisor`, the supervisor's tick of it. `Some(None)`: no action by the deadline; `None`: termination
    /// requested.
    fn await_answer(
        &mut self,
        worker: &Worker,
        deadline: Instant,
        need_action: bool,
    ) -> Result<Option<Option<Answer>>, BridgeError> {
        let mut action = None;
        let mut ticked = !self.config.await_supervisor;
        loop {
            self.ports.actions.drain_events()?;
            while let Some(a) = self.ports.actions.receive()? {
                if a.episode == self.episode && a.step == self.step {
                    action = Some(Answer::of(&a));
                }
            }
            self.ports.ticks.drain_events()?;
            while let Some(t) = self.ports.ticks.receive()? {
                ticked |= (t.episode, t.step) >= (self.episode, self.step);
            }
            if ticked && (action.is_some() || !need_action) {
                // The supervisor's instruction switch (sent before its tick) is in the inbox.
                self.receive_instructions()?;
                return Ok(Some(action));
            }
            let now = Instant::now();
            if now >= deadline {
                self.summary.missed_ticks += u64::from(!ticked);
                return Ok(Some(action));
            }
            if !self.wait(worker, deadline - now)? {
                return Ok(None);
            }
        }
    }

    /// Waits until `tick`, returning the newest action that arrived for this episode.
    fn await_tick(
        &mut self,
        worker: &Worker,
        tick: Instant,
    ) -> Result<Option<Option<Answer>>, BridgeError> {
        let mut newest = None;
        loop {
            self.ports.actions.drain_events()?;
            while let Some(a) = self.ports.actions.receive()? {
                if a.episode == self.episode {
                    newest = Some(Answer::of(&a));
                }
            }
            let now = Instant::now();
            if now >= tick {
                return Ok(Some(newest));
            }
            if !self.wait(worker, tick - now)? {
                return Ok(None);
            }
        }
    }

    /// Sleeps up to `timeout`; false on a termination request.
    fn wait(&mut self, worker: &Worker, timeout: Duration) -> Result<bool, BridgeError> {
        let wake = worker.wait_for(timeout)?;
        self.receive_instructions()?;
        if self.ports.heartbeat.due() {
            self.heartbeat(ProcessState::Running, "")?;
        }
        Ok(wake != Wake::Stop)
    }

    /// Waits until the supervisor's first instruction is in, so that the first frame is
    /// rendered under it in every run. False: termination requested.
    fn await_first_instruction(&mut self, worker: &Worker) -> Result<bool, BridgeError> {
        let deadline = Instant::now() + FIRST_INSTRUCTION_TIMEOUT;
        while self.ports.instructions.current_id().is_none() {
            let now = Instant::now();
            if now >= deadline {
                return Err(BridgeError::NoInstruction(FIRST_INSTRUCTION_TIMEOUT));
            }
            // History reaches a new subscriber without an event: poll, don't just wait.
            if !self.wait(worker, (deadline - now).min(FIRST_INSTRUCTION_POLL))? {
                return Ok(false);
            }
        }
        Ok(true)
    }

    fn receive_instructions(&mut self) -> Result<(), BridgeError> {
        self.ports
            .instructions
            .receive(&self.ports.heartbeat, self.counters())?;
        self.instruction_id = self.ports.instructions.current_id().unwrap_or(0);
        Ok(())
    }

    fn counters(&self) -> Counters {
        Counters {
            episode: self.episode,
            step: self.step,
            frames: self.summary.frames,
            outputs: self.summary.frames,
            missed_deadlines: self.summary.misses,
            refused: self.ports.instructions.refused(),
        }
    }

    fn heartbeat(&mut self, state: ProcessState, message: &str) -> Result<(), PortError> {
        self.ports.heartbeat.send(state, &self.counters(), message)
    }

    /// Generates the episode's world while the heartbeat goes on: a large world takes seconds,
    /// more under load, longer than the supervisor waits for a heartbeat.
    fn generate_world(
        &mut self,
        seed: u64,
        pixels: &mut [u8; FRAME_BYTES],
        state: &mut WorldState,
    ) -> Result<(), BridgeError> {
        let started = Instant::now();
        let crafter = self.crafter;
        let what = format!("generating the world of seed {seed}");
        // The first world is part of the start: "running" follows the first frame.
        let now = if self.summary.frames == 0 {
            ProcessState::Starting
        } else {
            ProcessState::Running
        };
        self.ports
            .heartbeat
            .while_busy(now, &self.counters(), &what, || {
                crafter.reset(seed, pixels, state)
            })??;
        eprintln!(
            "env-bridge: episode {} world generated in {} ms",
            self.episode,
            started.elapsed().as_millis()
        );
        Ok(())
    }
}

/// `root/name`, or `root/name.rN` for the first free N when an earlier attempt of the same
/// episode (before a crash) is already there: no attempt overwrites another.
fn fresh_dir(root: &std::path::Path, name: &str) -> std::path::PathBuf {
    let first = root.join(name);
    if !first.exists() {
        return first;
    }
    (1..)
        .map(|n| root.join(format!("{name}.r{n}")))
        .find(|p| !p.exists())
        .unwrap_or(first)
}

/// Whether the frame of `step` (with `flags`) wakes an imaginator imagining every `every`
/// frames: the k-th frames it imagines from, an episode's first (a new world to imagine in)
/// and last (so it sees the episode end).
fn is_due(step: u64, flags: u32, every: u64) -> bool {
    flags & (Frame::EPISODE_START | Frame::EPISODE_END) != 0 || step.is_multiple_of(every.max(1))
}

fn sanitize(action: u8) -> u8 {
    if usize::from(action) < NUM_ACTIONS {
        action
    } else {
        NOOP
    }
}

fn boxed_state() -> Box<WorldState> {
    // SAFETY: WorldState is plain old data (integers and arrays): all-zero bytes are valid.
    unsafe { Box::new(std::mem::zeroed()) }
}

fn boxed_frame() -> Box<Frame> {
    // SAFETY: Frame is plain old data (integers and a byte array): all-zero bytes are valid.
    unsafe { Box::new(std::mem::zeroed()) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn due_frames_are_every_kth_and_each_episodes_first_and_last() {
        let due: Vec<u64> = (0..25).filter(|&s| is_due(s, 0, 10)).collect();
        assert_eq!(due, vec![0, 10, 20]);
        assert!(is_due(7, Frame::EPISODE_START, 10));
        assert!(is_due(13, Frame::EPISODE_END, 10));
        assert!((0..5).all(|s| is_due(s, 0, 1)), "k = 1: every frame");
    }

    #[test]
    fn only_a_move_into_the_lava_tile_steps_onto_lava() {
        // SAFETY: WorldState is plain old data: all-zero bytes are valid.
        let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
        state.semantic.fill(semantic::GRASS);
        let centre = coi_protocol::payload::SEMANTIC_SIZE / 2;
        // Lava one tile to the right (x + 1) of the player.
        state.semantic[(centre + 1) * coi_protocol::payload::SEMANTIC_SIZE + centre] =
            semantic::LAVA;
        assert_eq!(state.around(1, 0), semantic::LAVA);
        let stepping: Vec<u8> = (0..NUM_ACTIONS as u8)
            .filter(|&a| steps_onto_lava(&state, a))
            .collect();
        assert_eq!(
            stepping,
            vec![2],
            "move_right, and nothing else, enters the lava"
        );
    }
}
