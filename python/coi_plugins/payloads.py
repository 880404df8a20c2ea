"""ctypes mirrors of coi's payloads, field by field as `docs/payloads.md` documents them.

Each class's `type_name()` is the Rust type's `#[type_name]`; its `SERVICE`, `HISTORY`,
`MAX_BUFFER`, `MAX_PUBLISHERS`, `MAX_SUBSCRIBERS` and `WAKES` are the Rust `Topic` constants.
`tests/tests/python_plugin.rs` fails if any size, alignment, offset or setting here differs from
the Rust side.
"""

import ctypes

u8, i8, u32, i32, u64, f32 = (ctypes.c_uint8, ctypes.c_int8, ctypes.c_uint32, ctypes.c_int32,
                              ctypes.c_uint64, ctypes.c_float)

FRAME_BYTES = 64 * 64 * 3
GOAL_MAX_DIM = 1024
INSTRUCTION_MAX_BYTES = 256
SEMANTIC_SIZE = 64
STATUS_MESSAGE_BYTES = 128
NO_GOAL = 2**64 - 1


class Payload(ctypes.Structure):
    """A payload: its type name and its service's settings (the Rust `Topic` defaults)."""

    TYPE_NAME = ""
    SERVICE = ""
    HISTORY = 0
    MAX_BUFFER = 2
    MAX_PUBLISHERS = 2
    MAX_SUBSCRIBERS = 6
    WAKES = True

    @classmethod
    def type_name(cls):
        return cls.TYPE_NAME


class Frame(Payload):
    """One rendered Crafter observation."""
    TYPE_NAME, SERVICE, MAX_BUFFER = "coi::Frame", "frame", 32
    EPISODE_START, EPISODE_END, PLAYER_DIED = 1, 2, 4
    _fields_ = [("episode", u64), ("step", u64), ("seed", u64), ("rendered_ns", u64),
                ("sent_ns", u64), ("flags", u32), ("instruction_id", u32),
                ("pixels", u8 * FRAME_BYTES)]


class WorldState(Payload):
    """Privileged Crafter state of the frame with the same episode and step."""
    TYPE_NAME, SERVICE, MAX_BUFFER, WAKES = "coi::WorldState", "world_state", 32, False
    _fields_ = [("episode", u64), ("step", u64), ("player_x", i32), ("player_y", i32),
                ("world_width", u32), ("world_height", u32), ("daylight", f32),
                ("facing_x", i8), ("facing_y", i8), ("sleeping", u8), ("dead", u8),
                ("inventory", u8 * 16), ("achievements", u32 * 22),
                ("semantic", u8 * (SEMANTIC_SIZE * SEMANTIC_SIZE))]


class Action(Payload):
    """The policy's answer to one frame."""
    TYPE_NAME, SERVICE, MAX_BUFFER = "coi::Action", "action", 32
    _fields_ = [("episode", u64), ("step", u64), ("goal_seq", u64), ("goal_step", u64),
                ("decide_ns", u64), ("action", u8), ("source", u8), ("flags", u8),
                ("reserved", u8 * 5)]


class Instruction(Payload):
    """The instruction in force (UTF-8 text)."""
    TYPE_NAME, SERVICE, HISTORY, MAX_BUFFER = "coi::Instruction", "instruction", 1, 4
    _fields_ = [("id", u32), ("len", u32), ("published_ns", u64),
                ("text", u8 * INSTRUCTION_MAX_BYTES)]

    def decoded(self):
        """(text, None), or (None, why) when a receiver must refuse it (as the Rust side does)."""
        if not 1 <= self.len <= INSTRUCTION_MAX_BYTES:
            return None, f"length {self.len} outside 1..={INSTRUCTION_MAX_BYTES}"
        try:
            text = bytes(self.text[:self.len]).decode("utf-8")
        except UnicodeDecodeError as e:
            return None, f"not valid UTF-8 at byte {e.start}"
        return (text, None) if text.strip() else (None, "only whitespace")


class Imagination(Payload):
    """An imagined sub-goal image, published with the goal of the same `seq`."""
    TYPE_NAME, SERVICE, HISTORY = "coi::Imagination", "imagination", 1
    _fields_ = [("seq", u64), ("source_episode", u64), ("source_step", u64),
                ("started_ns", u64), ("finished_ns", u64), ("instruction_id", u32),
                ("producer", u32), ("pixels", u8 * FRAME_BYTES)]


class Goal(Payload):
    """The goal the policy acts toward (for the PolicyNet a C × 9 × 9 map, flattened)."""
    TYPE_NAME, SERVICE, HISTORY = "coi::Goal", "goal", 1
    _fields_ = [("seq", u64), ("source_episode", u64), ("source_step", u64),
                ("published_ns", u64), ("instruction_id", u32), ("producer", u32),
                ("dim", u32), ("reserved", u32), ("embedding", f32 * GOAL_MAX_DIM)]


class OracleFrame(Payload):
    """The scripted expert's frame some steps ahead (privileged; evaluation only)."""
    TYPE_NAME, SERVICE, HISTORY, WAKES = "coi::OracleFrame", "oracle", 1, False
    _fields_ = [("source_episode", u64), ("source_step", u64), ("steps", u64),
                ("instruction_id", u32), ("reserved", u32), ("pixels", u8 * FRAME_BYTES)]


class Status(Payload):
    """A process's heartbeat and reports."""
    TYPE_NAME, SERVICE, MAX_BUFFER, MAX_PUBLISHERS = "coi::Status", "status", 16, 8
    _fields_ = [("sent_ns", u64), ("episode", u64), ("step", u64), ("frames", u64),
                ("outputs", u64), ("missed_deadlines", u64), ("refused", u64),
                ("process", u32), ("state", u32), ("pid", u32), ("message_kind", u32),
                ("message_len", u32), ("reserved", u32), ("message", u8 * STATUS_MESSAGE_BYTES)]


class Tick(Payload):
    """The supervisor has handled a frame (lockstep collection only)."""
    TYPE_NAME, SERVICE, MAX_BUFFER = "coi::Tick", "tick", 8
    _fields_ = [("episode", u64), ("step", u64)]


ALL = [Frame, WorldState, Action, Instruction, Imagination, Goal, OracleFrame, Status, Tick]

# `Status.process`, `Status.state`, `Status.message_kind`, `Goal.producer`.
PROCESS_IMAGINATOR, PROCESS_LINK, PROCESS_REMOTE_LINK = 3, 4, 5
STATE_STARTING, STATE_RUNNING, STATE_FINISHED, STATE_FAILED = 1, 2, 3, 4
MESSAGE_NONE, MESSAGE_NOTE, MESSAGE_REFUSAL = 0, 1, 2
PRODUCER_PYTHON = 8
