"""An example subscriber: joins a running deployment read-only and prints, once a second, the
frames and goals it saw, the instruction in force and the goal's age in frames.

    python -m coi_plugins.watch --deployment NAME [--frames N]

It opens the deployment's services without creating them (it waits until the deployment has),
sleeps in a WaitSet on the frame and goal notifications and exits after N frames, when the
deployment ends (its frames without a publisher for 2 s) or on SIGINT/SIGTERM, printing a JSON
summary.
"""

import argparse
import json
import time

import iceoryx2 as iox2

from . import payloads as p
from .deployment import Deployment


def open_when_there(deployment, node, payload, buffer, timeout_s):
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return deployment.receiver(node, payload, buffer, create=False)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deployment", required=True)
    ap.add_argument("--frames", type=int, default=0, help="exit after this many frames (0: never)")
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the services")
    args = ap.parse_args(argv)
    deployment = Deployment(args.deployment)
    node = deployment.node("observer")
    frames = open_when_there(deployment, node, p.Frame, 4, args.timeout)
    goals = open_when_there(deployment, node, p.Goal, 2, args.timeout)
    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    guards = [waitset.attach_notification(frames.listener),
              waitset.attach_notification(goals.listener),
              waitset.attach_interval(iox2.Duration.from_millis(1000))]
    seen = dict(frames=0, goals=0, producers=set(), goal_dims=set(), largest_goal_age=0)
    goal = None
    last_print = time.monotonic()
    unpublished_since = None
    while not args.frames or seen["frames"] < args.frames:
        _, result = waitset.wait_and_process()
        if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
            break
        goals.drain_events()
        while (g := goals.receive()) is not None:
            goal = g
            seen["goals"] += 1
            seen["producers"].add(g.producer)
            seen["goal_dims"].add(g.dim)
        frames.drain_events()
        while (not args.frames or seen["frames"] < args.frames) and \
                (f := frames.receive()) is not None:
            seen["frames"] += 1
            if goal is not None and goal.source_episode == f.episode:
                seen["largest_goal_age"] = max(seen["largest_goal_age"], f.step - goal.source_step)
        if frames.service.dynamic_config.number_of_publishers > 0:
            unpublished_since = None
        elif seen["frames"] and time.monotonic() - (unpublished_since or time.monotonic()) >= 2.0:
            break  # the deployment ended
        elif seen["frames"] and unpublished_since is None:
            unpublished_since = time.monotonic()
        if time.monotonic() - last_print >= 1.0:
            last_print = time.monotonic()
            print(f"watch: {seen['frames']} frames, {seen['goals']} goals", flush=True)
    del guards
    print(json.dumps({k: sorted(v) if isinstance(v, set) else v for k, v in seen.items()}))


if __name__ == "__main__":
    main()
