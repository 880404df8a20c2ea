"""One end of a link between two hosts' coi deployments, over zenoh.

`python -m coi_plugins.link --config JSON` (the supervisor starts both ends when a task file
places imaginator-proc on a remote host, and restarts them like any process). The config is
`coi_protocol::config::LinkConfig`: the zenoh key, the remote end's endpoint, and which of the
deployment's services this end `send`s to zenoh and which it `receive`s from zenoh into its
deployment. The acting host's end (`local`) sends frames and instructions and receives goals,
imaginations and statuses; the remote end does the opposite. Every sample crosses unchanged: the
payload's bytes, as `docs/payloads.md` lays them out, on the key `coi/<key>/<service>`.

Each end wakes on its deployment's events (never spins): the main thread carries samples to
zenoh; a second thread, with its own node, publishes what zenoh brings and reports a `Status`
every 250 ms. What makes a link survive a network:
- frames travel best-effort (zenoh drops them when the link is congested or down: only the
  newest matters), instructions reliably at interactive priority;
- when the other end appears (the first connection, or a reconnection after zenoh's lease
  expired), each end sends it again the newest sample of every service with history (the
  instruction in force; the goal and imagination in force), as iceoryx2's history does for a
  late subscriber on one host.
Exit codes follow coi's contract: 78 (a setup failure, never retried) for a missing package or
a config zenoh refuses, 1 for a failure while running or an endpoint it cannot open now (a
predecessor may still hold the port).
"""

import argparse
import ctypes
import json
import os
import queue
import struct
import sys
import threading
import time

EXIT_SETUP = 78
try:
    import iceoryx2 as iox2
    import zenoh

    from . import payloads as p
    from .deployment import Deployment
except ImportError as _missing:  # a missing package: a restart won't help (run ./setup.sh)
    print(f"coi_plugins.link: {_missing}; run ./setup.sh", file=sys.stderr)
    sys.exit(EXIT_SETUP)

HEARTBEAT_S = 0.25
BY_SERVICE = {payload.SERVICE: payload for payload in p.ALL}
# Frames, the oracle's look-ahead frames and imaginations (25 KB, for display) are worth only
# their newest copy: dropped under congestion. Instructions, goals and statuses (whose silence
# makes the supervisor kill a process) are small and travel reliably, above them.
BEST_EFFORT = {"frame", "oracle", "imagination"}
# Seconds the second thread may take to open its ports.
STARTUP_S = 30


def zenoh_config(config):
    """A peer that talks to the other end only: no multicast scouting, no gossip."""
    conf = zenoh.Config()
    endpoint = json.dumps([config["endpoint"]])
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # Only the network is zenoh's here: on one host, coi's shared memory is iceoryx2's.
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if config["end"] == "remote":
        conf.insert_json5("listen/endpoints", endpoint)
    else:
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/endpoints", endpoint)
        # Keep trying until the remote end listens (it may start later, or restart).
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000, '
                                           '"period_increase_factor": 2}')
    conf.insert_json5("transport/link/tx/lease", str(int(config.get("lease_ms", 10000))))
    return conf


class Heartbeat:
    """This end's `Status` in its own deployment (the remote end's travels on with the rest)."""

    def __init__(self, sender, kind):
        self.sender, self.kind, self.last = sender, kind, None
        self.counters = dict(episode=0, step=0, frames=0, outputs=0, refused=0)
        self.lock = threading.Lock()

    def count(self, key, n=1):
        with self.lock:
            self.counters[key] += n

    def due(self):
        return self.last is None or time.monotonic() - self.last >= HEARTBEAT_S

    def send(self, state, message="", kind=p.MESSAGE_NOTE):
        self.last = time.monotonic()
        with self.lock:
            counters = dict(self.counters)
        status = p.Status(sent_ns=time.monotonic_ns(), process=self.kind, state=state,
                          pid=os.getpid(), **counters)
        data = message.encode("utf-8")[:p.STATUS_MESSAGE_BYTES]
        status.message_kind = kind if data else p.MESSAGE_NONE
        status.message_len = len(data)
        status.message[:len(data)] = data
        self.sender.send(status)


class Link:
    """Both directions of one end: its zenoh session, its ports, the newest samples."""

    def __init__(self, config, zenoh_conf, deployment):
        self.config, self.deployment = config, deployment
        self.kind = p.PROCESS_REMOTE_LINK if config["end"] == "remote" else p.PROCESS_LINK
        self.node_name = "remote-link" if config["end"] == "remote" else "link"
        prefix = f"coi/{config['key']}"
        self.inbox = queue.SimpleQueue()
        self.stop = threading.Event()
        self.notes = queue.SimpleQueue()
        # The newest sample of every sent service with history; only the main thread touches it.
        self.latest = {}
        # Set by zenoh's thread when the other end appears; the main thread then replays.
        self.replay = threading.Event()
        self.failure = None
        self.heartbeat = None  # made by the second thread, with its ports
        self.session = zenoh.open(zenoh_conf)
        self.publishers = {}
        for service in config["send"]:
            best_effort = service in BEST_EFFORT
            self.publishers[service] = self.session.declare_publisher(
                f"{prefix}/{service}",
                congestion_control=(zenoh.CongestionControl.DROP if best_effort
                                    else zenoh.CongestionControl.BLOCK),
                priority=(zenoh.Priority.DATA if best_effort
                          else zenoh.Priority.INTERACTIVE_HIGH),
                express=True)
        self.subscribers = [
            self.session.declare_subscriber(f"{prefix}/{service}", self.arrived(service))
            for service in config["receive"]]
        # Each end announces itself and watches for the other's announcement.
        me, other = ("remote", "local") if config["end"] == "remote" else ("local", "remote")
        self.token = self.session.liveliness().declare_token(f"{prefix}/@link/{me}")
        self.watch = self.session.liveliness().declare_subscriber(
            f"{prefix}/@link/{other}", self.other_end, history=True)

    def arrived(self, service):
        def handler(sample):
            self.inbox.put((service, sample.payload.to_bytes()))
        return handler

    def other_end(self, sample):
        # On zenoh's thread: only flags, so that a replay never overtakes a newer sample that
        # the main thread is putting at this moment.
        if sample.kind == zenoh.SampleKind.PUT:
            self.notes.put("the other end is here")
            self.replay.set()
        else:
            self.notes.put("the other end is gone")

    def carry_out(self):
        """Main thread: wakes on the deployment's samples and puts them on zenoh."""
        node = self.deployment.node(self.node_name)
        receivers = {s: self.deployment.receiver(node, BY_SERVICE[s], BY_SERVICE[s].MAX_BUFFER)
                     for s in self.config["send"]}
        waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
        guards = [waitset.attach_notification(r.listener) for r in receivers.values()
                  if r.payload.WAKES]
        # Wakes with nothing to carry too: to replay for a new other end, and to notice that the
        # second thread ended.
        guards.append(waitset.attach_interval(iox2.Duration.from_millis(100)))
        try:
            while not self.stop.is_set():
                _, result = waitset.wait_and_process()
                if result in (iox2.WaitSetRunResult.TerminationRequest,
                              iox2.WaitSetRunResult.Interrupt):
                    break
                for service, receiver in receivers.items():
                    receiver.drain_events()
                    while (data := receiver.receive_bytes()) is not None:
                        self.carry(service, receiver.payload, data)
                if self.replay.is_set():
                    self.replay.clear()
                    for service, data in self.latest.items():
                        self.publishers[service].put(data)
        finally:
            del guards
            self.stop.set()

    def carry(self, service, payload, data):
        self.publishers[service].put(data)
        self.heartbeat.count("frames")
        if payload.HISTORY > 0:
            self.latest[service] = data
        if service == "frame":
            # `Frame` begins with its episode and step (u64 each).
            episode, step = struct.unpack_from("=QQ", data)
            with self.heartbeat.lock:
                c = self.heartbeat.counters
                c["episode"], c["step"] = episode, step

    def bring_in(self):
        """Second thread: publishes what zenoh brings, reports a heartbeat every 250 ms. A
        failure ends the link (the supervisor restarts it)."""
        try:
            self.publish_arrivals()
        except Exception as e:  # handed to the main thread, which exits with it
            self.failure = e
            if self.heartbeat is not None:
                self.heartbeat.send(p.STATE_FAILED, f"{type(e).__name__}: {e}")
        finally:
            self.ready.set()
            self.stop.set()

    def publish_arrivals(self):
        node = self.deployment.node(self.node_name)
        senders = {s: self.deployment.sender(node, BY_SERVICE[s]) for s in self.config["receive"]}
        status = senders.get("status") or self.deployment.sender(node, p.Status)
        self.heartbeat = Heartbeat(status, self.kind)
        self.ready.set()
        while not self.stop.is_set():
            for service, data in self.arrivals():
                payload = BY_SERVICE[service]
                if len(data) == ctypes.sizeof(payload):
                    senders[service].send(payload.from_buffer_copy(data))
                    self.heartbeat.count("outputs")
                else:
                    self.heartbeat.count("refused")
                    self.heartbeat.send(p.STATE_RUNNING, f"{service}: {len(data)} bytes, "
                                        f"not the {ctypes.sizeof(payload)} of its payload",
                                        p.MESSAGE_REFUSAL)
            for sender in senders.values():
                sender.update_connections()
            while not self.notes.empty():
                self.heartbeat.send(p.STATE_RUNNING, self.notes.get())
            if self.heartbeat.due():
                self.heartbeat.send(p.STATE_RUNNING)
        self.heartbeat.send(p.STATE_FINISHED, "stopped")

    def arrivals(self):
        """What zenoh brought since the last call (waiting up to a heartbeat's period for the
        first), in order, but of a best-effort service only its newest sample: after an outage
        the backlog arrives at once, and its older frames are stale."""
        try:
            batch = [self.inbox.get(timeout=HEARTBEAT_S)]
        except queue.Empty:
            return []
        while True:
            try:
                batch.append(self.inbox.get_nowait())
            except queue.Empty:
                break
        newest = {service: i for i, (service, _) in enumerate(batch) if service in BEST_EFFORT}
        return [(service, data) for i, (service, data) in enumerate(batch)
                if newest.get(service, i) == i]

    def run(self):
        """Carries until a termination request or a failure of either thread; returns the
        exit code."""
        self.ready = threading.Event()
        inbound = threading.Thread(target=self.bring_in, name="bring-in", daemon=True)
        inbound.start()
        try:
            if not self.ready.wait(STARTUP_S):
                print(f"coi_plugins.link: the ports took more than {STARTUP_S} s to open",
                      file=sys.stderr)
                return 1
            if not self.stop.is_set():
                self.carry_out()
        finally:
            self.stop.set()
            inbound.join(timeout=2)
            self.token.undeclare()
            self.session.close()
        if self.failure is not None:
            print(f"coi_plugins.link: {type(self.failure).__name__}: {self.failure}",
                  file=sys.stderr)
            return 1
        return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="coi_protocol::config::LinkConfig as JSON")
    config = json.loads(parser.parse_args().config)
    try:
        conf = zenoh_config(config)
    except (zenoh.ZError, KeyError, ValueError) as e:  # a bad config: a restart won't help
        print(f"coi_plugins.link: the link's config: {e}", file=sys.stderr)
        return EXIT_SETUP
    try:
        link = Link(config, conf, Deployment())
    except zenoh.ZError as e:  # e.g. the port still held by a predecessor: worth a restart
        print(f"coi_plugins.link: opening zenoh on {config['endpoint']!r}: {e}",
              file=sys.stderr)
        return 1
    return link.run()


if __name__ == "__main__":
    sys.exit(main())
