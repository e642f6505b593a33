"""The wire protocol shared with the firmware: message table, codec, framing.

The table is ``messages.json`` (see ``docs/protocol.md``).
"""

from robotkit.protocol.codec import (
    REJECT_REASONS,
    Ack,
    Action,
    ActionDiscrete,
    Body,
    CalibrationData,
    Codec,
    Configure,
    Empty,
    Error,
    Header,
    Observation,
    Packet,
    SafetyTrip,
    StartEpisode,
    Stream,
)
from robotkit.protocol.framing import CobsError, FrameSplitter, cobs_decode, cobs_encode, crc16
from robotkit.protocol.messages import (
    MAX_PACKET,
    NO_ACK,
    PROTOCOL_VERSION,
    ROBOT_KIND_OF,
    AckStatus,
    ErrorCode,
    MessageId,
    RobotKind,
    table,
)

__all__ = [
    "MAX_PACKET",
    "NO_ACK",
    "PROTOCOL_VERSION",
    "REJECT_REASONS",
    "ROBOT_KIND_OF",
    "Ack",
    "AckStatus",
    "Action",
    "ActionDiscrete",
    "Body",
    "CalibrationData",
    "CobsError",
    "Codec",
    "Configure",
    "Empty",
    "Error",
    "ErrorCode",
    "FrameSplitter",
    "Header",
    "MessageId",
    "Observation",
    "Packet",
    "RobotKind",
    "SafetyTrip",
    "StartEpisode",
    "Stream",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "table",
]
