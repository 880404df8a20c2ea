"""The goal-producer process in Python: takes imaginator-proc's place in a deployment.

`python -m coi_plugins.worker --config JSON` (the supervisor starts it when a task file says
`producer = "python"` and restarts it like any process). The config is imaginator-proc's
(`coi_protocol::config::ImaginatorProcConfig`); its `plugin` names the producer class as
`module:Class`. The class is built with the config (a dict) and gives goals:

    class MyProducer:
        def __init__(self, config): ...
        def produce(self, frame, instruction):
            # frame: uint8 array [64, 64, 3]; instruction: the text in force.
            # Return the goal embedding (float32, at most 1024 values; the PolicyNet's map
            # for the committed policy), optionally with an imagined RGB frame as
            # (goal, image), or None for no goal from this frame.

Like imaginator-proc it wakes on frames and instructions (never spins), imagines from the newest
frame once it is `every` steps past the last one it imagined from (and on each episode's first),
publishes the goal with an `Imagination` of the same `seq`, and reports a `Status` every 250 ms.
Exit codes follow coi's contract: 78 (a setup failure, never retried) when the plugin cannot be
loaded, 1 when it fails while running (the supervisor restarts the process).
"""

import argparse
import importlib
import json
import os
import sys
import time
from collections import deque

EXIT_SETUP = 78
# One core, as imaginator-proc's candle (`DEFAULT_THREADS`): the other belongs to the policy.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
try:
    import iceoryx2 as iox2
    import numpy as np

    from . import payloads as p
    from .deployment import Deployment
except ImportError as _missing:  # a missing package: a restart won't help (run ./setup.sh)
    print(f"coi_plugins.worker: {_missing}; run ./setup.sh", file=sys.stderr)
    sys.exit(EXIT_SETUP)

HEARTBEAT_S = 0.25
RECENT_INSTRUCTIONS = 16


class Heartbeat:
    """Sends this process's `Status`, as `coi_protocol::Heartbeat` does."""

    def __init__(self, sender):
        self.sender = sender
        self.last = None
        self.counters = dict(episode=0, step=0, frames=0, outputs=0, refused=0)

    def due(self):
        return self.last is None or time.monotonic() - self.last >= HEARTBEAT_S

    def send(self, state, message="", kind=p.MESSAGE_NOTE):
        self.last = time.monotonic()
        status = p.Status(sent_ns=time.monotonic_ns(), process=p.PROCESS_IMAGINATOR,
                          state=state, pid=os.getpid(), **self.counters)
        data = message.encode("utf-8")[:p.STATUS_MESSAGE_BYTES]
        status.message_kind = kind if data else p.MESSAGE_NONE
        status.message_len = len(data)
        status.message[:len(data)] = data
        self.sender.send(status)


def load_plugin(spec, config):
    module, _, name = (spec or "").partition(":")
    if not module or not name:
        raise ValueError(f"plugin {spec!r} must be 'module:Class'")
    return getattr(importlib.import_module(module), name)(config)


class Producer:
    """The loop's state: ports, the instructions seen, the last frame imagined from."""

    def __init__(self, deployment, config):
        self.node = deployment.node("imaginator-proc")
        self.frames = deployment.receiver(self.node, p.Frame, 1)
        self.instructions = deployment.receiver(self.node, p.Instruction, 4)
        self.imaginations = deployment.sender(self.node, p.Imagination)
        self.goals = deployment.sender(self.node, p.Goal)
        self.heartbeat = Heartbeat(deployment.sender(self.node, p.Status))
        self.every = max(1, int(config.get("every", 25)))
        self.recent = deque(maxlen=RECENT_INSTRUCTIONS)
        self.last_source = None
        # From the clock, so a restarted producer continues above its predecessors' goals.
        self.next_seq = time.monotonic_ns()

    def receive_instructions(self):
        self.instructions.drain_events()
        while (ins := self.instructions.receive()) is not None:
            text, why = ins.decoded()
            if text is None:
                self.heartbeat.counters["refused"] += 1
                self.heartbeat.send(p.STATE_RUNNING, f"instruction {ins.id}: {why}",
                                    p.MESSAGE_REFUSAL)
            else:
                self.recent.append((ins.id, text))

    def due(self, frame):
        if self.last_source is None:
            return True
        episode, step = self.last_source
        return frame.episode != episode or frame.step >= step + self.every

    def on_wake(self, plugin):
        self.receive_instructions()
        self.frames.drain_events()
        frame = self.frames.latest()
        if frame is not None:
            c = self.heartbeat.counters
            c["frames"] += 1
            c["episode"], c["step"] = frame.episode, frame.step
            # No action follows an episode's end frame: nothing to imagine for.
            ended = frame.flags & p.Frame.EPISODE_END
            if self.recent and not ended and self.due(frame):
                self.imagine(frame, plugin)
        self.goals.update_connections()
        if self.heartbeat.due():
            self.heartbeat.send(p.STATE_RUNNING)

    def imagine(self, frame, plugin):
        instruction_id, text = self.recent[-1]
        started = time.monotonic_ns()
        pixels = np.frombuffer(bytes(frame.pixels), np.uint8).reshape(64, 64, 3)
        out = plugin.produce(pixels, text)
        if out is None:
            return  # no goal from this frame; the next frame tries again
        goal_values, image = out if isinstance(out, tuple) and len(out) == 2 else (out, None)
        values = np.asarray(goal_values, np.float32).ravel()
        if not 0 < values.size <= p.GOAL_MAX_DIM or not np.isfinite(values).all():
            raise ValueError(f"a goal must be 1..{p.GOAL_MAX_DIM} finite values, got {values.size}")
        seq, self.next_seq = self.next_seq, self.next_seq + 1
        imagination = p.Imagination(seq=seq, source_episode=frame.episode,
                                    source_step=frame.step, started_ns=started,
                                    finished_ns=time.monotonic_ns(),
                                    instruction_id=instruction_id, producer=p.PRODUCER_PYTHON)
        if image is not None:
            data = np.asarray(image, np.uint8).reshape(-1)
            if data.size != p.FRAME_BYTES:
                raise ValueError(f"an imagination must be 64x64 RGB, got {data.size} values")
            np.frombuffer(imagination.pixels, np.uint8)[:] = data
        goal = p.Goal(seq=seq, source_episode=frame.episode, source_step=frame.step,
                      instruction_id=instruction_id, producer=p.PRODUCER_PYTHON,
                      dim=values.size)
        np.frombuffer(goal.embedding, np.float32)[:values.size] = values
        goal.published_ns = time.monotonic_ns()
        self.goals.send(goal)
        self.imaginations.send(imagination)
        self.heartbeat.counters["outputs"] += 1
        self.last_source = (frame.episode, frame.step)


def run(config):
    if config.get("continuous"):
        print("coi_plugins.worker: `continuous` is not supported; use `every`", file=sys.stderr)
        return EXIT_SETUP
    producer = Producer(Deployment(), config)
    producer.heartbeat.send(p.STATE_STARTING, f"loading {config.get('plugin')}")
    try:
        plugin = load_plugin(config.get("plugin"), config)
    except Exception as e:  # any failure to load is a setup failure: a restart won't help
        producer.heartbeat.send(p.STATE_FAILED, f"loading the plugin: {e}")
        print(f"coi_plugins.worker: loading the plugin: {e!r}", file=sys.stderr)
        return EXIT_SETUP
    producer.heartbeat.send(p.STATE_RUNNING)
    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    guards = [waitset.attach_notification(producer.frames.listener),
              waitset.attach_notification(producer.instructions.listener),
              waitset.attach_interval(iox2.Duration.from_millis(int(HEARTBEAT_S * 1000)))]
    try:
        producer.on_wake(plugin)  # what is already there (a restarted process)
        while True:
            _, result = waitset.wait_and_process()
            if result in (iox2.WaitSetRunResult.TerminationRequest,
                          iox2.WaitSetRunResult.Interrupt):
                break
            producer.on_wake(plugin)
    except Exception as e:
        producer.heartbeat.send(p.STATE_FAILED, f"{type(e).__name__}: {e}")
        raise
    del guards
    producer.heartbeat.send(p.STATE_FINISHED, "stopped by signal")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="{}", help="imaginator-proc's config as JSON")
    args = ap.parse_args(argv)
    sys.exit(run(json.loads(args.config)))


if __name__ == "__main__":
    main()
