"""The message table as Python enums; ``messages.json`` is the table, a test keeps them equal.

The enums are written out (not generated at import) so that they read as the table does and
type checkers see them. Retired ids stay here as comments and in ``retired_messages``.
"""

from __future__ import annotations

import enum
import json
from functools import cache
from importlib import resources
from typing import Any

PROTOCOL_VERSION = 3
"""The newest header.version this side speaks (the policy messages came with 2, the discrete
action table with 3)."""

MIN_PROTOCOL_VERSION = 1
"""The oldest header.version a receiver accepts: every version 1 message is still stamped 1
(``SINCE_VERSION``), so a version 1 peer keeps working with a newer one."""

HEADER_SIZE = 24
"""Bytes of the fixed header."""

MAX_PAYLOAD = 128
"""Largest payload a packet may carry."""

CRC_SIZE = 2
"""The CRC-16 that ends every packet."""

MAX_PACKET = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE

NO_ACK = 0xFFFF_FFFF
"""header.ack_seq when no action has been applied yet (``Reading.ack_seq`` = -1)."""


class RobotKind(enum.IntEnum):
    """header.robot_kind."""

    PENDULUM = 1
    QUADRUPED = 2


class MessageId(enum.IntEnum):
    """header.message_id: the one table of message ids."""

    # device -> host, stream (MQTT topic "obs", QoS 0)
    OBSERVATION = 0x01
    # host -> device, stream (topic "action", QoS 0)
    ACTION = 0x10
    ACTION_DISCRETE = 0x11
    # host -> device, commands (topic "cmd", QoS 1)
    PING = 0x20
    START_EPISODE = 0x21
    STREAM = 0x22
    CONFIGURE = 0x23
    READ_CALIBRATION = 0x24
    WRITE_CALIBRATION = 0x25
    SAFE_STOP = 0x26
    POLICY_BEGIN = 0x27  # since version 2
    POLICY_CHUNK = 0x28  # since version 2
    POLICY_COMMIT = 0x29  # since version 2
    MODE = 0x2A  # since version 2
    ACTION_TABLE = 0x2B  # since version 3
    # device -> host, events (topic "event", QoS 1)
    ACK = 0x30
    SAFETY_TRIP = 0x31
    ERROR = 0x32
    CALIBRATION = 0x33
    # retired ids: none yet (never reuse one; list it here and in messages.json)


class AckStatus(enum.IntEnum):
    """ACK.status."""

    OK = 0
    BAD_VALUE = 1
    BAD_CALIBRATION = 2
    BUSY = 3
    BAD_POLICY = 4


class ErrorCode(enum.IntEnum):
    """ERROR.code."""

    BAD_PACKET = 1
    WRONG_VERSION = 2
    WRONG_ROBOT = 3
    BAD_ACTION = 4
    UNKNOWN_MESSAGE = 5
    INTERNAL = 6
    POLICY_TOO_LARGE = 7
    POLICY_SEQUENCE = 8
    POLICY_TRUNCATED = 9
    POLICY_BAD_CRC = 10
    POLICY_WRONG_ROBOT = 11
    POLICY_WRONG_SHAPE = 12
    POLICY_BAD_FORMAT = 13
    NO_POLICY = 14


class ControlMode(enum.IntEnum):
    """MODE.mode: who drives the servos."""

    HOST = 0
    ONBOARD = 1


POLICY_CHUNK_MAX = 120
"""Blob bytes one POLICY_CHUNK carries at most."""


STREAM_MESSAGES = frozenset({MessageId.OBSERVATION, MessageId.ACTION, MessageId.ACTION_DISCRETE})
COMMANDS = frozenset(
    {
        MessageId.PING,
        MessageId.START_EPISODE,
        MessageId.STREAM,
        MessageId.CONFIGURE,
        MessageId.READ_CALIBRATION,
        MessageId.WRITE_CALIBRATION,
        MessageId.SAFE_STOP,
        MessageId.POLICY_BEGIN,
        MessageId.POLICY_CHUNK,
        MessageId.POLICY_COMMIT,
        MessageId.MODE,
        MessageId.ACTION_TABLE,
    }
)
POLICY_MESSAGES = frozenset(
    {MessageId.POLICY_BEGIN, MessageId.POLICY_CHUNK, MessageId.POLICY_COMMIT, MessageId.MODE}
)
SINCE_VERSION = {
    message: 3 if message is MessageId.ACTION_TABLE else 2 if message in POLICY_MESSAGES else 1
    for message in MessageId
}
"""The version that introduced each message: the header.version it is stamped with."""
EVENTS = frozenset({MessageId.ACK, MessageId.SAFETY_TRIP, MessageId.ERROR, MessageId.CALIBRATION})
FROM_DEVICE = frozenset({MessageId.OBSERVATION}) | EVENTS
"""Messages a device sends (everything else is sent by the host)."""

TOPIC_OF = {
    MessageId.OBSERVATION: "obs",
    MessageId.ACTION: "action",
    MessageId.ACTION_DISCRETE: "action",
    **dict.fromkeys(COMMANDS, "cmd"),
    **dict.fromkeys(EVENTS, "event"),
}
"""MQTT topic (after ``robotkit/<robot-id>/``) each message travels on."""

QOS_OF_TOPIC = {"obs": 0, "action": 0, "cmd": 1, "event": 1, "status": 1}

ROBOT_KIND_OF = {"pendulum": RobotKind.PENDULUM, "quadruped": RobotKind.QUADRUPED}


@cache
def table() -> dict[str, Any]:
    """The language-neutral table, ``robotkit/protocol/messages.json``."""
    text = resources.files("robotkit.protocol").joinpath("messages.json").read_text("utf-8")
    loaded: dict[str, Any] = json.loads(text)
    return loaded
