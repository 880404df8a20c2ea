"""Opening a coi deployment's services from Python, exactly as every coi process opens them.

A deployment named `<name>` keeps its iceoryx2 files under the prefix `coi_<name>_`; each
payload's service is `coi/<service>` with its settings from `payloads`, paired with an event
service of the same name on which every send notifies (unless the payload does not wake).
"""

import ctypes
import os

import iceoryx2 as iox2

from .payloads import Payload

DEPLOYMENT_ENV = "COI_DEPLOYMENT"
# Nodes per service, as the Rust side opens them (`protocol/src/deployment.rs`).
MAX_NODES = 12


class Sender:
    """Publishes samples of one payload type and notifies its listeners."""

    def __init__(self, node, payload):
        name = iox2.ServiceName.new(f"coi/{payload.SERVICE}")
        self.payload = payload
        self.service = _pubsub(node, name, payload)
        self.publisher = self.service.publisher_builder().create()
        self.notifier = _event(node, name, payload).notifier_builder().create()
        self.subscribers = 0

    def send(self, value):
        """Publishes `value` (an instance of the payload type) and wakes the receivers."""
        sample = self.publisher.loan_uninit()
        sample.write_payload(value).send()
        if self.payload.WAKES:
            self.notifier.notify()

    def update_connections(self):
        """Hands the history to subscribers that appeared since the last send; a restarted
        process wakes for it."""
        self.publisher.update_connections()
        now = self.service.dynamic_config.number_of_subscribers
        if self.payload.WAKES and self.payload.HISTORY > 0 and now > self.subscribers:
            self.notifier.notify()
        self.subscribers = now


class Receiver:
    """Receives samples of one payload type; attach `listener` to a WaitSet to sleep."""

    def __init__(self, node, payload, buffer, create=True):
        name = iox2.ServiceName.new(f"coi/{payload.SERVICE}")
        self.payload = payload
        self.service = _pubsub(node, name, payload, create)
        self.subscriber = (self.service.subscriber_builder()
                           .buffer_size(max(1, min(buffer, payload.MAX_BUFFER))).create())
        self.listener = _event(node, name, payload, create).listener_builder().create()

    def drain_events(self):
        """Consumes pending notifications (else the WaitSet fires again at once)."""
        self.listener.try_wait()

    def receive(self):
        """The oldest pending sample, copied out of shared memory, or None."""
        sample = self.subscriber.receive()
        if sample is None:
            return None
        value = self.payload()
        ctypes.memmove(ctypes.byref(value), sample.payload_ptr, ctypes.sizeof(value))
        return value

    def receive_bytes(self):
        """The oldest pending sample's bytes, unchanged (what a link carries), or None."""
        sample = self.subscriber.receive()
        if sample is None:
            return None
        return ctypes.string_at(sample.payload_ptr, ctypes.sizeof(self.payload))

    def latest(self):
        """The newest pending sample (the older ones are dropped), or None."""
        newest = None
        while (value := self.receive()) is not None:
            newest = value
        return newest


class Deployment:
    """One named coi deployment (default: the `COI_DEPLOYMENT` the supervisor sets)."""

    def __init__(self, name=None):
        self.name = name or os.environ[DEPLOYMENT_ENV]
        self.config = iox2.config.default()
        self.config.global_cfg.prefix = iox2.FileName.new(f"coi_{self.name}_")

    def node(self, name):
        """This process's node, named as coi names its roles (`imaginator-proc`, `probe`)."""
        return (iox2.NodeBuilder.new()
                .name(iox2.NodeName.new(name))
                .config(self.config)
                .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
                .create(iox2.ServiceType.Ipc))

    def sender(self, node, payload: type[Payload]):
        return Sender(node, payload)

    def receiver(self, node, payload: type[Payload], buffer, create=True):
        """A receiver; with `create=False` (an observer) the service must exist already."""
        return Receiver(node, payload, buffer, create)


def _pubsub(node, name, payload, create=True):
    builder = (node.service_builder(name)
               .publish_subscribe(payload)
               .history_size(payload.HISTORY)
               .subscriber_max_buffer_size(payload.MAX_BUFFER)
               .max_publishers(payload.MAX_PUBLISHERS)
               .max_subscribers(payload.MAX_SUBSCRIBERS)
               .max_nodes(MAX_NODES))
    return builder.open_or_create() if create else builder.open()


def _event(node, name, payload, create=True):
    builder = (node.service_builder(name)
               .event()
               .max_notifiers(payload.MAX_PUBLISHERS)
               .max_listeners(payload.MAX_SUBSCRIBERS)
               .max_nodes(MAX_NODES))
    return builder.open_or_create() if create else builder.open()
