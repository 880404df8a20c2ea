//! The policy process loop: wake on frames, act on the newest one with the newest goal.

use std::collections::VecDeque;
use std::ops::Deref;
use std::time::{Duration, Instant};

use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::iceoryx2::sample::Sample;
use coi_protocol::payload::{Action, Frame, Goal, NO_GOAL, ProcessKind, ProcessState, WorldState};
use coi_protocol::{
    Counters, Deployment, DeploymentError, Heartbeat, InstructionInbox, PortError, Receiver, Role,
    Sender, WaitError, Wake, Worker,
};

use crate::policy::{Observation, Policy, PolicyError};

const WORLD_HISTORY: usize = 8;
/// Longest wait of a (re)started policy for the goal in force: more than the imaginator's
/// heartbeat period, on whose tick it connects newcomers even when no frame comes.
const GOAL_HISTORY_WAIT: Duration = Duration::from_millis(300);

/// The policy process's ports.
#[derive(Debug)]
pub struct PolicyPorts {
    _node: Node<ipc::Service>,
    frames: Receiver<Frame>,
    states: Receiver<WorldState>,
    goals: Receiver<Goal>,
    instructions: InstructionInbox,
    actions: Sender<Action>,
    heartbeat: Heartbeat,
}

impl PolicyPorts {
    /// Opens the node and ports in `deployment`.
    pub fn open(deployment: &Deployment) -> Result<Self, DeploymentError> {
        let node = deployment.node(Role::Process(ProcessKind::Policy))?;
        Ok(Self {
            frames: deployment.receiver(&node, 2)?,
            states: deployment.receiver(&node, 4)?,
            goals: deployment.receiver(&node, 2)?,
            instructions: InstructionInbox::new(deployment.receiver(&node, 4)?),
            actions: deployment.sender(&node)?,
            heartbeat: Heartbeat::new(deployment.sender(&node)?, ProcessKind::Policy),
            _node: node,
        })
    }

    /// The heartbeat, for reports before the loop starts (loading a model).
    pub fn heartbeat(&self) -> &Heartbeat {
        &self.heartbeat
    }
}

/// How the process waits for goals.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PolicyConfig {
    /// Synchronous baseline (the paper's Algorithm 2): on every frame whose step is a multiple
    /// of `k`, wait for the goal imagined from that very frame before acting. `None` (the coi
    /// design) never waits.
    pub sync_every: Option<u64>,
    /// Longest wait for a synchronous goal.
    pub sync_timeout: Duration,
}

/// Why the loop stopped.
#[derive(Debug, thiserror::Error)]
pub enum ProcError {
    /// A port failed.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The wake-up loop failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// What the loop did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ProcSummary {
    /// Frames acted on.
    pub actions: u64,
    /// Frames skipped for want of their world state.
    pub skipped: u64,
}

/// The goal the policy acts toward: the newest one received, as long as it belongs to the
/// episode being played. A goal imagined from another episode's world points at nothing in
/// this one, so an episode start drops it, and one that arrives late from an earlier episode
/// is not taken.
#[derive(Debug)]
struct GoalInForce<G> {
    goal: Option<G>,
    episode: u64,
}

impl<G: Deref<Target = Goal>> GoalInForce<G> {
    fn new() -> Self {
        Self {
            goal: None,
            episode: 0,
        }
    }

    fn receive(&mut self, goal: G) {
        if goal.source_episode >= self.episode {
            self.goal = Some(goal);
        }
    }

    /// Called with each frame before acting on it.
    fn on_frame(&mut self, frame: &Frame) {
        self.episode = frame.episode;
        self.goal = self.goal.take().filter(|g| {
            if frame.is_start() {
                // The imaginator may already have answered this very frame.
                (g.source_episode, g.source_step) == (frame.episode, frame.step)
            } else {
                g.source_episode >= frame.episode
            }
        });
    }

    fn get(&self) -> Option<&Goal> {
        self.goal.as_deref()
    }
}

struct State<'a> {
    ports: &'a PolicyPorts,
    goal: GoalInForce<Sample<ipc::Service, Goal, ()>>,
    /// Recent world states, oldest first: a state newer than the frame being handled can
    /// already be there (the env sends the next state before the next frame).
    worlds: VecDeque<Box<WorldState>>,
    summary: ProcSummary,
    counters: Counters,
}

/// Acts on frames until a termination signal.
pub fn run(
    ports: &PolicyPorts,
    policy: &mut dyn Policy,
    config: PolicyConfig,
) -> Result<ProcSummary, ProcError> {
    let mut st = State {
        ports,
        goal: GoalInForce::new(),
        worlds: VecDeque::new(),
        summary: ProcSummary::default(),
        counters: Counters::default(),
    };
    st.heartbeat(ProcessState::Running, "")?;
    Worker::new()?.serve(
        &[&ports.frames, &ports.goals, ports.instructions.receiver()],
        |worker, wake| {
            if wake == Wake::Started {
                return st.await_goal_in_force(worker);
            }
            ports.frames.drain_events()?;
            let frame = ports.frames.latest()?;
            // After taking the frame: the instruction it was rendered under is in the queue now.
            st.receive_side_inputs()?;
            if let Some(frame) = frame {
                st.act(&frame, policy, config, worker)?;
            }
            if ports.heartbeat.due() {
                st.heartbeat(ProcessState::Running, "")?;
            }
            Ok(())
        },
    )?;
    st.heartbeat(ProcessState::Finished, "stopped by signal")?;
    Ok(st.summary)
}

impl State<'_> {
    /// Before the first action: a restarted policy takes the goal in force. The goal service
    /// keeps the newest goal (history 1); a live imaginator hands it over, and notifies, as soon
    /// as it sees the new subscriber (on its next frame or tick). Bounded by
    /// [`GOAL_HISTORY_WAIT`] for an imaginator busy imagining; without a goal publisher (a
    /// first start, a dead imaginator) there is nothing to wait for.
    fn await_goal_in_force(&mut self, worker: &Worker) -> Result<(), ProcError> {
        if self.ports.goals.publishers() == 0 {
            return Ok(());
        }
        let deadline = Instant::now() + GOAL_HISTORY_WAIT;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            self.ports.goals.drain_events()?;
            if let Some(goal) = self.ports.goals.latest()? {
                self.goal.receive(goal);
                return Ok(());
            }
            if worker.wait_for(left)? == Wake::Stop {
                return Ok(());
            }
        }
        Ok(())
    }

    fn receive_side_inputs(&mut self) -> Result<(), ProcError> {
        self.ports.goals.drain_events()?;
        if let Some(goal) = self.ports.goals.latest()? {
            self.goal.receive(goal);
        }
        self.count();
        self.ports
            .instructions
            .receive(&self.ports.heartbeat, self.counters)?;
        Ok(())
    }

    fn act(
        &mut self,
        frame: &Frame,
        policy: &mut dyn Policy,
        config: PolicyConfig,
        worker: &Worker,
    ) -> Result<(), ProcError> {
        let received = Instant::now();
        self.counters.frames += 1;
        (self.counters.episode, self.counters.step) = (frame.episode, frame.step);
        if frame.is_end() {
            return Ok(());
        }
        self.goal.on_frame(frame);
        if frame.is_start() {
            policy.begin_episode(frame.episode);
        }
        if let Some(k) = config.sync_every
            && k > 0
            && frame.step.is_multiple_of(k)
        {
            self.await_goal_from(frame, config.sync_timeout, worker)?;
        }
        if policy.needs_world_state() {
            while let Some(state) = self.ports.states.receive()? {
                if self.worlds.len() == WORLD_HISTORY {
                    self.worlds.pop_front();
                }
                self.worlds.push_back(Box::new(*state));
            }
        }
        let world = self
            .worlds
            .iter()
            .find(|w| w.episode == frame.episode && w.step == frame.step)
            .map(|w| &**w);
        // The instruction the frame was rendered under, not a newer one that overtook it.
        let instruction = self.ports.instructions.for_frame(frame.instruction_id);
        let obs = Observation {
            frame,
            world,
            goal: self.goal.get(),
            instruction: instruction.as_ref().map(|(id, t)| (*id, t.as_str())),
        };
        let decision = match policy.act(&obs) {
            Ok(decision) => decision,
            Err(PolicyError::NoWorldState { episode, step }) => {
                // Nothing to act on: the env applies noop on its deadline and counts the miss.
                self.summary.skipped += 1;
                let message =
                    format!("no world state for episode {episode} step {step}; not acting");
                return Ok(self.heartbeat(ProcessState::Running, &message)?);
            }
            Err(e) => return Err(e.into()),
        };
        let (goal_seq, goal_step) = self
            .goal
            .get()
            .map_or((NO_GOAL, NO_GOAL), |g| (g.seq, g.source_step));
        let source = policy.source() as u8;
        let decide_ns = received.elapsed().as_nanos() as u64;
        self.ports.actions.send_with(|a| {
            a.episode = frame.episode;
            a.step = frame.step;
            a.goal_seq = goal_seq;
            a.goal_step = goal_step;
            a.decide_ns = decide_ns;
            a.action = decision.action;
            a.source = source;
            a.flags = if decision.perturbed {
                Action::PERTURBED
            } else {
                0
            };
        })?;
        self.summary.actions += 1;
        Ok(())
    }

    /// Synchronous baseline: block until the goal made from `frame` arrives (or time out).
    fn await_goal_from(
        &mut self,
        frame: &Frame,
        timeout: Duration,
        worker: &Worker,
    ) -> Result<(), ProcError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.receive_side_inputs()?;
            if self
                .goal
                .get()
                .is_some_and(|g| g.source_episode == frame.episode && g.source_step >= frame.step)
            {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            if worker.wait_for(deadline - now)? == Wake::Stop {
                return Ok(());
            }
        }
    }

    fn count(&mut self) {
        self.counters.outputs = self.summary.actions;
        self.counters.refused = self.ports.instructions.refused();
    }

    fn heartbeat(&mut self, state: ProcessState, message: &str) -> Result<(), PortError> {
        self.count();
        self.ports.heartbeat.send(state, &self.counters, message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(episode: u64, step: u64, seq: u64) -> Box<Goal> {
        // SAFETY: Goal is plain old data: all-zero bytes are valid.
        let mut g: Box<Goal> = unsafe { Box::new(std::mem::zeroed()) };
        (g.source_episode, g.source_step, g.seq, g.dim) = (episode, step, seq, 4);
        g
    }

    fn frame(episode: u64, step: u64, flags: u32) -> Box<Frame> {
        // SAFETY: Frame is plain old data: all-zero bytes are valid.
        let mut f: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        (f.episode, f.step, f.flags) = (episode, step, flags);
        f
    }

    #[test]
    fn a_goal_does_not_survive_an_episode_start() {
        let mut held = GoalInForce::new();
        held.on_frame(&frame(0, 0, Frame::EPISODE_START));
        held.receive(goal(0, 40, 7));
        held.on_frame(&frame(0, 41, 0));
        assert_eq!(
            held.get().map(|g| g.seq),
            Some(7),
            "kept within its episode"
        );
        held.on_frame(&frame(1, 0, Frame::EPISODE_START));
        assert!(
            held.get().is_none(),
            "episode 0's goal acted on in episode 1"
        );
        // The imaginator's answer to episode 0's last frames, arriving late.
        held.receive(goal(0, 50, 8));
        held.on_frame(&frame(1, 1, 0));
        assert!(
            held.get().is_none(),
            "a late goal of episode 0 taken in episode 1"
        );
        held.receive(goal(1, 1, 9));
        assert_eq!(held.get().map(|g| g.seq), Some(9));
    }

    #[test]
    fn a_goal_made_from_the_start_frame_itself_is_kept() {
        let mut held = GoalInForce::new();
        held.receive(goal(3, 0, 11));
        held.on_frame(&frame(3, 0, Frame::EPISODE_START));
        assert_eq!(held.get().map(|g| g.seq), Some(11));
    }
}
