//! The imaginator loop.

use coi_protocol::clock::monotonic_ns;
use coi_protocol::config::AdaptiveRefresh;
use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::payload::{
    Frame, GOAL_MAX_DIM, Goal, GoalProducer, Imagination, ProcessKind, ProcessState,
};
use coi_protocol::{
    Counters, Deployment, DeploymentError, Heartbeat, InstructionInbox, PortError, Receiver, Role,
    Sender, WaitError, Worker,
};

use crate::producer::{Output, ProduceError, Producer};

/// When to imagine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Schedule {
    /// On the newest frame once it is at least `k` steps past the last imagined one (and on
    /// each episode's first frame).
    Every(u64),
    /// Start the next imagination as soon as one finishes.
    Continuous,
    /// Once the goal in force is reached or stale (and on each episode's first frame).
    Adaptive(AdaptiveRefresh),
}

/// Adaptive refresh judges a goal reached only this many steps after its source frame or
/// later: a floor against imagining again at every frame (an imagination that copies its
/// frame is reached at once).
const MIN_REACH_AGE: u64 = 2;

/// The goal in force, as adaptive refresh measures it.
#[derive(Debug)]
struct InForce {
    goal: Vec<f32>,
    /// ‖φ(source frame) − goal‖.
    start: f32,
}

/// Why adaptive refresh imagined again, and how near the policy came to its goals.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Refreshes {
    /// The policy reached the goal in force.
    pub reached: u64,
    /// The goal in force was stale.
    pub stale: u64,
    /// Of `reached`: goals at φ distance 0 from their source frame (nothing to reach).
    pub copies: u64,
    /// By the goal's age in frames: the sum and count of ‖φ(frame) − goal‖ as a share of
    /// ‖φ(source frame) − goal‖ on the frames judged (below 1: nearer than at the start).
    pub share_by_age: Vec<(f64, u64)>,
}

impl Refreshes {
    fn note(&mut self, age: u64, share: f32) {
        let age = age as usize;
        if self.share_by_age.len() <= age {
            self.share_by_age.resize(age + 1, (0.0, 0));
        }
        self.share_by_age[age].0 += f64::from(share);
        self.share_by_age[age].1 += 1;
    }

    /// "age: mean share (frames)" for every age judged.
    pub fn shares(&self) -> String {
        let ages = self.share_by_age.iter().enumerate();
        ages.filter(|(_, (_, n))| *n > 0)
            .map(|(age, (sum, n))| format!("{age}: {:.2} ({n})", sum / *n as f64))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn distance(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len(), "φ and the goal are of one space");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

/// The imaginator's ports.
#[derive(Debug)]
pub struct ImaginatorPorts {
    _node: Node<ipc::Service>,
    frames: Receiver<Frame>,
    instructions: InstructionInbox,
    imaginations: Sender<Imagination>,
    goals: Sender<Goal>,
    heartbeat: Heartbeat,
}

impl ImaginatorPorts {
    /// Opens the node and ports in `deployment`; with `due_frames_only`, frames wake it only
    /// when env-bridge marks them due ([`coi_protocol::FRAME_DUE`]).
    pub fn open(deployment: &Deployment, due_frames_only: bool) -> Result<Self, DeploymentError> {
        let node = deployment.node(Role::Process(ProcessKind::Imaginator))?;
        Ok(Self {
            frames: if due_frames_only {
                deployment.receiver_woken_by(&node, 1, coi_protocol::FRAME_DUE)?
            } else {
                deployment.receiver(&node, 1)?
            },
            instructions: InstructionInbox::new(deployment.receiver(&node, 4)?),
            imaginations: deployment.sender(&node)?,
            goals: deployment.sender(&node)?,
            heartbeat: Heartbeat::new(deployment.sender(&node)?, ProcessKind::Imaginator),
            _node: node,
        })
    }

    /// The heartbeat, for reports before the loop starts (loading a model).
    pub fn heartbeat(&self) -> &Heartbeat {
        &self.heartbeat
    }

    /// One more receiver on the imaginator's node, for a producer that reads a service of
    /// its own (the oracle's look-ahead frames).
    pub fn extra_receiver<T: coi_protocol::Topic>(
        &self,
        deployment: &Deployment,
        buffer: usize,
    ) -> Result<Receiver<T>, DeploymentError> {
        Ok(deployment.receiver(&self._node, buffer)?)
    }
}

/// Why the loop stopped.
#[derive(Debug, thiserror::Error)]
pub enum ProcError {
    /// A port failed.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The producer failed.
    #[error(transparent)]
    Produce(#[from] ProduceError),
    /// The wake-up loop failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
}

struct State<'a> {
    ports: &'a ImaginatorPorts,
    schedule: Schedule,
    /// The frame the schedule counts from: the last one imagined from on schedule (with a
    /// fixed k, the k-th frame at or before it).
    last_source: Option<(u64, u64)>,
    /// The instruction the last goal was imagined under: another one in force imagines at
    /// once (a goal of the old instruction would lead the policy astray until the next one).
    imagined_under: Option<u32>,
    in_force: Option<InForce>,
    /// φ of the last frame adaptive refresh measured, with its (episode, step).
    judged: Option<((u64, u64), Vec<f32>)>,
    refreshes: Refreshes,
    next_seq: u64,
    counters: Counters,
}

/// Imagines until a termination signal; returns the number of goals published and, under
/// adaptive refresh, why each came.
pub fn run(
    ports: &ImaginatorPorts,
    producer: &mut dyn Producer,
    schedule: Schedule,
) -> Result<(u64, Refreshes), ProcError> {
    // Sequence numbers start at the clock, so a restarted imaginator continues above every
    // goal its predecessors published.
    let mut st = State::new(ports, schedule, monotonic_ns());
    st.report(ProcessState::Running, "")?;
    Worker::new()?.serve(&[&ports.frames, ports.instructions.receiver()], |_, _| {
        st.on_wake(producer)
    })?;
    st.report(ProcessState::Finished, "stopped by signal")?;
    Ok((st.counters.outputs, st.refreshes))
}

impl<'a> State<'a> {
    fn new(ports: &'a ImaginatorPorts, schedule: Schedule, first_seq: u64) -> Self {
        Self {
            ports,
            schedule,
            last_source: None,
            imagined_under: None,
            in_force: None,
            judged: None,
            refreshes: Refreshes::default(),
            next_seq: first_seq,
            counters: Counters::default(),
        }
    }

    /// One wake-up: take instructions, imagine from the newest frame when due, beat.
    fn on_wake(&mut self, producer: &mut dyn Producer) -> Result<(), ProcError> {
        self.receive_instructions()?;
        self.ports.frames.drain_events()?;
        if let Some(frame) = self.ports.frames.latest()? {
            self.counters.frames += 1;
            (self.counters.episode, self.counters.step) = (frame.episode, frame.step);
            if self.due(&frame, &*producer)? {
                self.imagine(&frame, producer)?;
                if self.schedule == Schedule::Continuous {
                    // Go on at once with the newest frame instead of waiting for the next one.
                    self.ports.frames.drain_events()?;
                    while let Some(next) = self.ports.frames.latest()? {
                        (self.counters.episode, self.counters.step) = (next.episode, next.step);
                        self.receive_instructions()?;
                        self.imagine(&next, producer)?;
                    }
                }
            }
        }
        self.ports.goals.update_connections()?;
        if self.ports.heartbeat.due() {
            self.report(ProcessState::Running, "")?;
        }
        Ok(())
    }

    fn due(&mut self, frame: &Frame, producer: &dyn Producer) -> Result<bool, ProcError> {
        if self.ports.instructions.current_id().is_none() || frame.is_end() {
            return Ok(false);
        }
        let Some((episode, step)) = self.last_source else {
            return Ok(true);
        };
        if episode != frame.episode || self.switched() {
            return Ok(true);
        }
        let age = frame.step.saturating_sub(step);
        Ok(match self.schedule {
            Schedule::Continuous => true,
            Schedule::Every(k) => age >= k,
            Schedule::Adaptive(refresh) => {
                if age >= refresh.stale {
                    self.refreshes.stale += 1;
                    true
                } else if age >= MIN_REACH_AGE
                    && self.in_force.is_some()
                    && let Some(phi) = self.phi(frame, producer)?
                    && let Some(held) = &self.in_force
                {
                    // An imagination that φ cannot tell from its frame shows nothing to reach:
                    // it gives way as soon as a goal may.
                    let reached = if held.start > 0.0 {
                        let share = distance(&phi, &held.goal) / held.start;
                        self.refreshes.note(age, share);
                        share <= refresh.reach
                    } else {
                        self.refreshes.copies += 1;
                        true
                    };
                    self.refreshes.reached += u64::from(reached);
                    reached
                } else {
                    false
                }
            }
        })
    }

    /// Another instruction is in force than the last goal's.
    fn switched(&self) -> bool {
        self.imagined_under
            .is_some_and(|id| Some(id) != self.ports.instructions.current_id())
    }

    fn receive_instructions(&mut self) -> Result<(), PortError> {
        self.ports
            .instructions
            .receive(&self.ports.heartbeat, self.counters)
    }

    fn report(&mut self, state: ProcessState, message: &str) -> Result<(), PortError> {
        self.counters.refused = self.ports.instructions.refused();
        self.ports.heartbeat.send(state, &self.counters, message)
    }

    fn imagine(&mut self, frame: &Frame, producer: &mut dyn Producer) -> Result<(), ProcError> {
        let Some((instruction_id, text)) = self.ports.instructions.current() else {
            return Ok(());
        };
        let started_ns = monotonic_ns();
        let mut imagination = self.ports.imaginations.loan()?;
        let mut goal = self.ports.goals.loan()?;
        let mut source_step = frame.step;
        let dim = producer.produce(
            frame,
            &text,
            Output {
                pixels: &mut imagination.payload_mut().pixels,
                embedding: &mut goal.payload_mut().embedding,
                source_step: &mut source_step,
            },
        )?;
        if dim == 0 && producer.kind() != GoalProducer::Delay {
            // No goal to give (the oracle has no look-ahead for this frame yet): an empty one
            // would make the policy act unconditionally under a goal's name. Publish nothing;
            // `last_source` stays, so the next frame tries again.
            return Ok(());
        }
        let finished_ns = monotonic_ns();
        let seq = self.next_seq;
        self.next_seq += 1;
        let kind = producer.kind() as u32;
        let im = imagination.payload_mut();
        im.seq = seq;
        im.source_episode = frame.episode;
        im.source_step = source_step;
        im.started_ns = started_ns;
        im.finished_ns = finished_ns;
        im.instruction_id = instruction_id;
        im.producer = kind;
        let g = goal.payload_mut();
        g.seq = seq;
        g.source_episode = frame.episode;
        g.source_step = source_step;
        g.instruction_id = instruction_id;
        g.producer = kind;
        g.dim = dim.min(GOAL_MAX_DIM) as u32;
        let adaptive = matches!(self.schedule, Schedule::Adaptive(_));
        let held = adaptive.then(|| g.embedding[..g.dim as usize].to_vec());
        g.published_ns = monotonic_ns();
        self.ports.goals.send(goal)?;
        self.ports.imaginations.send(imagination)?;
        self.counters.outputs += 1;
        // A fixed k keeps its grid through a switch: a synchronous policy (Algorithm 2) waits
        // for the goal of every k-th frame.
        let off_grid = self.switched()
            && matches!(self.schedule, Schedule::Every(_))
            && self
                .last_source
                .is_some_and(|(episode, _)| episode == frame.episode);
        if !off_grid {
            // A fixed k counts from its grid: after a first imagination off it (a restarted
            // imaginator's), the next is due on the next k-th frame, one env-bridge marks due.
            let step = match self.schedule {
                Schedule::Every(k) if k > 0 => frame.step - frame.step % k,
                _ => frame.step,
            };
            self.last_source = Some((frame.episode, step));
        }
        self.imagined_under = Some(instruction_id);
        // After the goal is out: measuring where it starts must not delay it.
        if let Some(goal) = held {
            self.in_force = self.phi(frame, producer)?.map(|phi| InForce {
                start: distance(&phi, &goal),
                goal,
            });
        }
        Ok(())
    }

    /// φ of `frame`, computed once: the frame judged reached is the next goal's source frame.
    fn phi(
        &mut self,
        frame: &Frame,
        producer: &dyn Producer,
    ) -> Result<Option<Vec<f32>>, ProcError> {
        let key = (frame.episode, frame.step);
        if let Some((k, phi)) = &self.judged
            && *k == key
        {
            return Ok(Some(phi.clone()));
        }
        let phi = producer.frame_embedding(&frame.pixels)?;
        self.judged = phi.clone().map(|p| (key, p));
        Ok(phi)
    }
}

#[cfg(test)]
mod tests {
    use coi_protocol::payload::Instruction;

    use super::*;

    /// Writes `dim` ones, as `kind`.
    struct Fixed(GoalProducer, usize);

    impl Producer for Fixed {
        fn kind(&self) -> GoalProducer {
            self.0
        }

        fn produce(&mut self, _: &Frame, _: &str, out: Output<'_>) -> Result<usize, ProduceError> {
            out.embedding[..self.1].fill(1.0);
            Ok(self.1)
        }
    }

    /// Makes its goal from step `.0` of the episode, as the oracle does under load.
    struct FromEarlier(u64);

    impl Producer for FromEarlier {
        fn kind(&self) -> GoalProducer {
            GoalProducer::Oracle
        }

        fn produce(&mut self, _: &Frame, _: &str, out: Output<'_>) -> Result<usize, ProduceError> {
            out.embedding[..4].fill(1.0);
            *out.source_step = self.0;
            Ok(4)
        }
    }

    /// A deployment named for the test with the imaginator's ports and an instruction in
    /// force, sent by a probe (drop the probe's node and sender before releasing).
    fn instructed(
        name: &str,
    ) -> (
        Deployment,
        ImaginatorPorts,
        Node<ipc::Service>,
        Sender<Instruction>,
    ) {
        let deployment =
            Deployment::new(&format!("im{}-{name}", std::process::id())).expect("deployment");
        let ports = ImaginatorPorts::open(&deployment, false).expect("ports");
        let probe = deployment.node(Role::Probe).expect("node");
        let instructions: Sender<Instruction> = deployment.sender(&probe).expect("sender");
        let mut ins = instructions.loan().expect("loan");
        ins.payload_mut()
            .fill(1, b"go explore", monotonic_ns())
            .expect("instruction");
        instructions.send(ins).expect("send");
        (deployment, ports, probe, instructions)
    }

    /// Its goal is [10]; φ of a frame is its first pixel.
    struct Toward10;

    impl Producer for Toward10 {
        fn kind(&self) -> GoalProducer {
            GoalProducer::Imaginator
        }

        fn produce(&mut self, _: &Frame, _: &str, out: Output<'_>) -> Result<usize, ProduceError> {
            out.embedding[0] = 10.0;
            Ok(1)
        }

        fn frame_embedding(&self, pixels: &[u8]) -> Result<Option<Vec<f32>>, ProduceError> {
            Ok(Some(vec![f32::from(pixels[0])]))
        }
    }

    #[test]
    fn adaptive_refresh_imagines_again_when_the_goal_is_reached_or_stale() {
        let (deployment, ports, probe, instructions) = instructed("adaptive");
        let refresh = AdaptiveRefresh {
            reach: 0.5,
            stale: 8,
        };
        let mut st = State::new(&ports, Schedule::Adaptive(refresh), 1);
        st.receive_instructions().expect("poll");
        let mut producer = Toward10;
        // SAFETY: Frame is plain old data: all-zero bytes are valid.
        let mut frame: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        let mut at = |st: &mut State<'_>, episode: u64, step: u64, phi: u8| {
            (frame.episode, frame.step, frame.pixels[0]) = (episode, step, phi);
            st.due(&frame, &Toward10).expect("due")
        };
        assert!(at(&mut st, 0, 0, 0), "the first frame is imagined from");
        // SAFETY: as above.
        let source: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        st.imagine(&source, &mut producer).expect("imagine");
        let start = st.in_force.as_ref().map(|f| f.start);
        assert_eq!(start, Some(10.0), "the distance when the goal was made");
        assert!(!at(&mut st, 0, 1, 9), "reached, but on its first frame");
        assert!(!at(&mut st, 0, 3, 4), "6 away of 10: not reached");
        assert!(at(&mut st, 0, 4, 5), "5 away of 10: reached at reach 0.5");
        assert!(!at(&mut st, 0, 7, 0), "not reached, not stale");
        assert!(at(&mut st, 0, 8, 0), "stale after 8 steps");
        assert_eq!((st.refreshes.reached, st.refreshes.stale), (1, 1));
        assert_eq!(
            st.refreshes.shares(),
            "3: 0.60 (1), 4: 0.50 (1), 7: 1.00 (1)"
        );
        assert!(at(&mut st, 1, 1, 0), "a new episode imagines at once");
        // An imagination φ cannot tell from its frame: nothing to reach, it gives way early.
        // SAFETY: as above.
        let mut copied: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        (copied.episode, copied.step, copied.pixels[0]) = (1, 1, 10);
        st.imagine(&copied, &mut producer).expect("imagine");
        assert!(!at(&mut st, 1, 2, 10), "a copy, but on its first frame");
        assert!(at(&mut st, 1, 3, 10), "a copy gives way");
        assert_eq!(st.refreshes.copies, 1);
        drop((instructions, probe, ports));
        assert_eq!(deployment.release().ok(), Some(true));
    }

    #[test]
    fn a_new_instruction_imagines_at_once_and_a_fixed_k_keeps_its_grid() {
        let (deployment, ports, probe, instructions) = instructed("switch");
        let mut st = State::new(&ports, Schedule::Every(10), 1);
        st.receive_instructions().expect("poll");
        let mut producer = Fixed(GoalProducer::Imaginator, 4);
        // SAFETY: Frame is plain old data: all-zero bytes are valid.
        let mut frame: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        let mut step = |st: &mut State<'_>, step: u64| {
            frame.step = step;
            let due = st.due(&frame, &producer).expect("due");
            if due {
                st.imagine(&frame, &mut producer).expect("imagine");
            }
            due
        };
        assert!(step(&mut st, 0));
        assert!(!step(&mut st, 4), "the same instruction waits for k");
        let mut ins = instructions.loan().expect("loan");
        ins.payload_mut()
            .fill(2, b"collect wood", monotonic_ns())
            .expect("instruction");
        instructions.send(ins).expect("send");
        st.receive_instructions().expect("poll");
        assert!(step(&mut st, 5), "a new instruction imagines at once");
        assert_eq!(st.imagined_under, Some(2));
        assert!(!step(&mut st, 6), "once");
        assert!(step(&mut st, 10), "the grid of k = 10 stays");
        assert_eq!(st.counters.outputs, 3);
        // A restarted imaginator starts wherever the env is, and returns to the grid.
        let mut restarted = State::new(&ports, Schedule::Every(10), 9);
        restarted.receive_instructions().expect("poll");
        assert!(step(&mut restarted, 503), "a first frame imagines at once");
        assert!(!step(&mut restarted, 509));
        assert!(step(&mut restarted, 510), "the next k-th frame, not 513");
        drop((instructions, probe, ports));
        assert_eq!(deployment.release().ok(), Some(true));
    }

    /// φ is a count of its own calls.
    struct Counting(std::cell::Cell<u8>);

    impl Producer for Counting {
        fn kind(&self) -> GoalProducer {
            GoalProducer::Imaginator
        }

        fn produce(&mut self, _: &Frame, _: &str, _: Output<'_>) -> Result<usize, ProduceError> {
            Ok(0)
        }

        fn frame_embedding(&self, _: &[u8]) -> Result<Option<Vec<f32>>, ProduceError> {
            self.0.set(self.0.get() + 1);
            Ok(Some(vec![f32::from(self.0.get())]))
        }
    }

    #[test]
    fn the_frame_judged_reached_is_embedded_once() {
        let (deployment, ports, probe, instructions) = instructed("phi-once");
        let mut st = State::new(&ports, Schedule::Every(10), 1);
        let counting = Counting(std::cell::Cell::new(0));
        // SAFETY: Frame is plain old data: all-zero bytes are valid.
        let mut frame: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        frame.step = 7;
        assert_eq!(st.phi(&frame, &counting).expect("phi"), Some(vec![1.0]));
        assert_eq!(st.phi(&frame, &counting).expect("phi"), Some(vec![1.0]));
        frame.step = 8;
        assert_eq!(st.phi(&frame, &counting).expect("phi"), Some(vec![2.0]));
        drop((instructions, probe, ports));
        assert_eq!(deployment.release().ok(), Some(true));
    }

    #[test]
    fn an_empty_goal_is_published_only_by_the_delay_stand_in() {
        let (deployment, ports, probe, instructions) = instructed("empty");
        let goals: Receiver<Goal> = deployment.receiver(&probe, 8).expect("receiver");
        let mut st = State::new(&ports, Schedule::Every(10), 1);
        st.receive_instructions().expect("poll");
        assert!(ports.instructions.current().is_some());
        // SAFETY: Frame is plain old data: all-zero bytes are valid.
        let mut frame: Box<Frame> = unsafe { Box::new(std::mem::zeroed()) };
        frame.step = 20;

        st.imagine(&frame, &mut Fixed(GoalProducer::Oracle, 0))
            .expect("imagine");
        assert!(
            goals.receive().expect("receive").is_none(),
            "an empty oracle goal was published"
        );
        assert_eq!(st.last_source, None, "the next frame must try again");

        st.imagine(&frame, &mut Fixed(GoalProducer::Oracle, 8))
            .expect("imagine");
        let goal = goals
            .receive()
            .expect("receive")
            .expect("the oracle's goal");
        assert_eq!((goal.dim, goal.source_step), (8, 20));
        drop(goal);
        assert_eq!(st.last_source, Some((0, 20)));

        // A goal made from an earlier frame (the oracle's newest look-ahead) says so.
        frame.step = 21;
        st.imagine(&frame, &mut FromEarlier(20)).expect("imagine");
        let goal = goals
            .receive()
            .expect("receive")
            .expect("the earlier frame's goal");
        assert_eq!(goal.source_step, 20, "stamped with the frame it came from");
        drop(goal);

        st.imagine(&frame, &mut Fixed(GoalProducer::Delay, 0))
            .expect("imagine");
        let goal = goals
            .receive()
            .expect("receive")
            .expect("the stand-in's goal");
        assert_eq!(goal.producer, GoalProducer::Delay as u32);
        assert_eq!(goal.dim, 0);
        // Samples keep their port's node alive: drop them all before releasing.
        drop((goal, goals, instructions, probe, ports));
        assert_eq!(
            deployment.release().ok(),
            Some(true),
            "a node is still alive"
        );
    }
}
