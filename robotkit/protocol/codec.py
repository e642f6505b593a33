"""Packets to bytes and back, for one robot kind; malformed input is rejected and counted.

A packet is header (24 bytes) + payload + CRC-16, all little-endian (``messages.json``).
:meth:`Codec.decode` never raises on bad input: it returns ``None`` and counts the reason in
:attr:`Codec.rejected`, so a device keeps serving whatever arrives on its topics or line.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from robotkit.protocol.framing import crc16
from robotkit.protocol.messages import (
    CRC_SIZE,
    HEADER_SIZE,
    MAX_PAYLOAD,
    MIN_PROTOCOL_VERSION,
    NO_ACK,
    POLICY_CHUNK_MAX,
    PROTOCOL_VERSION,
    SINCE_VERSION,
    AckStatus,
    ControlMode,
    ErrorCode,
    MessageId,
    RobotKind,
    table,
)

_HEADER = struct.Struct("<BBBBIIQHH")
assert _HEADER.size == HEADER_SIZE
_CRC = struct.Struct("<H")

REJECT_REASONS = (
    "truncated",
    "oversized",
    "wrong_version",
    "bad_crc",
    "wrong_robot",
    "unknown_message",
    "bad_length",
    "bad_payload",
)
"""Keys of :attr:`Codec.rejected`."""


def dimensions(kind: RobotKind) -> tuple[int, int]:
    """(observation_dim, action_dim) of a robot kind, from the table."""
    for entry in table()["robot_kinds"]:
        if entry["id"] == kind:
            return int(entry["observation_dim"]), int(entry["action_dim"])
    raise ValueError(f"unknown robot kind {kind}")


def discrete_action_count(kind: RobotKind) -> int:
    """Entries of a robot kind's discrete action table (0: it has none), from the table."""
    for entry in table()["robot_kinds"]:
        if entry["id"] == kind:
            return int(entry["discrete_actions"])
    raise ValueError(f"unknown robot kind {kind}")


@dataclass(frozen=True)
class Header:
    """The fixed header of every packet."""

    robot_kind: int
    message_id: MessageId
    seq: int
    ack_seq: int = NO_ACK
    device_time_us: int = 0
    safety: int = 0
    version: int = PROTOCOL_VERSION


class Body(Protocol):
    """A typed payload: knows its message id and its bytes."""

    @property
    def message_id(self) -> MessageId: ...

    def pack(self) -> bytes: ...


@dataclass(frozen=True)
class Observation:
    message_id: ClassVar[MessageId] = MessageId.OBSERVATION
    values: np.ndarray
    """float32 observation in the robot spec's layout."""

    def pack(self) -> bytes:
        return np.asarray(self.values, dtype="<f4").tobytes()


@dataclass(frozen=True)
class Action:
    message_id: ClassVar[MessageId] = MessageId.ACTION
    values: np.ndarray
    """float32 continuous action, each in [-1, 1]."""

    def pack(self) -> bytes:
        return np.asarray(self.values, dtype="<f4").reshape(-1).tobytes()


@dataclass(frozen=True)
class ActionDiscrete:
    message_id: ClassVar[MessageId] = MessageId.ACTION_DISCRETE
    index: int

    def pack(self) -> bytes:
        return struct.pack("<B", self.index)


@dataclass(frozen=True)
class Empty:
    """A command without payload: PING, READ_CALIBRATION, SAFE_STOP, POLICY_COMMIT."""

    message_id: MessageId  # type: ignore[misc]

    def pack(self) -> bytes:
        return b""


@dataclass(frozen=True)
class StartEpisode:
    message_id: ClassVar[MessageId] = MessageId.START_EPISODE
    servo_stop_ms: int = 2000
    seed: int | None = None

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<IIB")

    def pack(self) -> bytes:
        seed = 0 if self.seed is None else self.seed & 0xFFFF_FFFF
        return self._LAYOUT.pack(self.servo_stop_ms, seed, 0 if self.seed is None else 1)


@dataclass(frozen=True)
class Stream:
    message_id: ClassVar[MessageId] = MessageId.STREAM
    enabled: bool

    def pack(self) -> bytes:
        return struct.pack("<B", 1 if self.enabled else 0)


@dataclass(frozen=True)
class Configure:
    message_id: ClassVar[MessageId] = MessageId.CONFIGURE
    filter_alpha: float = 0.0
    """0 keeps the current value."""
    stream_period_us: int = 0
    """0 keeps the current value."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<fI")

    def pack(self) -> bytes:
        return self._LAYOUT.pack(self.filter_alpha, self.stream_period_us)


@dataclass(frozen=True)
class CalibrationData:
    """WRITE_CALIBRATION or CALIBRATION: the record's bytes (see ``robotkit.calibration``)."""

    message_id: MessageId  # type: ignore[misc]
    record: bytes

    def pack(self) -> bytes:
        return self.record


@dataclass(frozen=True)
class PolicyBegin:
    """Start a policy upload of ``size`` bytes whose CRC-32 (zlib's) is ``crc32``."""

    message_id: ClassVar[MessageId] = MessageId.POLICY_BEGIN
    size: int
    crc32: int

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<II")

    def pack(self) -> bytes:
        return self._LAYOUT.pack(self.size & 0xFFFF_FFFF, self.crc32 & 0xFFFF_FFFF)


@dataclass(frozen=True)
class PolicyChunk:
    """``data`` (1 to ``POLICY_CHUNK_MAX`` bytes) at ``offset`` of the blob."""

    message_id: ClassVar[MessageId] = MessageId.POLICY_CHUNK
    offset: int
    data: bytes

    def pack(self) -> bytes:
        return struct.pack("<I", self.offset & 0xFFFF_FFFF) + bytes(self.data)


@dataclass(frozen=True)
class Mode:
    """Host control or the on-board policy."""

    message_id: ClassVar[MessageId] = MessageId.MODE
    mode: ControlMode

    def pack(self) -> bytes:
        return struct.pack("<B", self.mode)


@dataclass(frozen=True)
class ActionTable:
    """The discrete action table a board executes: each action's command step, in order."""

    message_id: ClassVar[MessageId] = MessageId.ACTION_TABLE
    command_deltas: tuple[float, ...]

    def pack(self) -> bytes:
        return np.asarray(self.command_deltas, dtype="<f4").reshape(-1).tobytes()


@dataclass(frozen=True)
class Ack:
    message_id: ClassVar[MessageId] = MessageId.ACK
    acked_message_id: int
    status: AckStatus
    acked_seq: int
    next_obs_seq: int

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBII")

    def pack(self) -> bytes:
        return self._LAYOUT.pack(
            self.acked_message_id, self.status, self.acked_seq, self.next_obs_seq
        )


@dataclass(frozen=True)
class SafetyTrip:
    message_id: ClassVar[MessageId] = MessageId.SAFETY_TRIP
    raised: int

    def pack(self) -> bytes:
        return struct.pack("<B", self.raised)


@dataclass(frozen=True)
class Error:
    message_id: ClassVar[MessageId] = MessageId.ERROR
    code: ErrorCode
    offending_message_id: int = 0
    offending_seq: int = 0
    text: str = ""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBI")
    MAX_TEXT: ClassVar[int] = 64

    def pack(self) -> bytes:
        text = self.text.encode("utf-8")[: self.MAX_TEXT]
        return self._LAYOUT.pack(self.code, self.offending_message_id, self.offending_seq) + text


@dataclass(frozen=True)
class Packet:
    header: Header
    body: Body


class PayloadError(ValueError):
    """A payload whose length or content does not fit its message's layout."""


class Codec:
    """Encoder and decoder for one robot kind (the observation and action sizes follow it)."""

    def __init__(self, kind: RobotKind) -> None:
        self.kind = RobotKind(kind)
        self.observation_dim, self.action_dim = dimensions(self.kind)
        self.discrete_actions = discrete_action_count(self.kind)
        self.rejected: Counter[str] = Counter(dict.fromkeys(REJECT_REASONS, 0))
        """Rejected packets by reason."""
        self.accepted = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    # -- encoding ------------------------------------------------------------------------
    def encode(
        self,
        body: Body,
        seq: int,
        ack_seq: int = NO_ACK,
        device_time_us: int = 0,
        safety: int = 0,
    ) -> bytes:
        payload = body.pack()
        if len(payload) > MAX_PAYLOAD:
            raise PayloadError(f"{body.message_id.name} payload of {len(payload)} bytes")
        header = _HEADER.pack(
            SINCE_VERSION[body.message_id],  # the oldest version that has it: v1 peers read it
            self.kind,
            body.message_id,
            safety & 0xFF,
            seq & 0xFFFF_FFFF,
            ack_seq & 0xFFFF_FFFF,
            device_time_us & 0xFFFF_FFFF_FFFF_FFFF,
            len(payload),
            0,
        )
        packet = header + payload
        return packet + _CRC.pack(crc16(packet))

    # -- decoding ------------------------------------------------------------------------
    def decode(self, data: bytes | bytearray | memoryview) -> Packet | None:
        """The packet in ``data``, or ``None`` (reason counted in :attr:`rejected`)."""
        reason = self._check(data)
        if reason is not None:
            self.rejected[reason] += 1
            return None
        raw = bytes(data)
        fields = _HEADER.unpack_from(raw)
        version, kind, message_id, safety, seq, ack_seq, time_us, length, _ = fields
        payload = raw[HEADER_SIZE : HEADER_SIZE + length]
        try:
            body = self._body(MessageId(message_id), payload)
        except (ValueError, struct.error):  # PayloadError, unknown enum value, bad UTF-8
            self.rejected["bad_payload"] += 1
            return None
        self.accepted += 1
        header = Header(kind, MessageId(message_id), seq, ack_seq, time_us, safety, version)
        return Packet(header, body)

    def _check(self, data: bytes | bytearray | memoryview) -> str | None:
        size = len(data)
        if size < HEADER_SIZE + CRC_SIZE:
            return "truncated"
        if size > HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE:
            return "oversized"
        if not MIN_PROTOCOL_VERSION <= data[0] <= PROTOCOL_VERSION:
            return "wrong_version"
        length = int.from_bytes(bytes(data[20:22]), "little")
        if length > MAX_PAYLOAD:
            return "oversized"
        if size < HEADER_SIZE + length + CRC_SIZE:
            return "truncated"
        if size > HEADER_SIZE + length + CRC_SIZE:
            return "bad_length"
        (stored,) = _CRC.unpack_from(bytes(data), HEADER_SIZE + length)
        if crc16(bytes(data[: HEADER_SIZE + length])) != stored:
            return "bad_crc"
        if data[1] != self.kind:
            return "wrong_robot"
        if data[2] not in MessageId._value2member_map_:
            return "unknown_message"
        if data[0] < SINCE_VERSION[MessageId(data[2])]:  # a version 1 packet has no such id
            return "unknown_message"
        return None

    def _fixed(self, payload: bytes, size: int, name: str) -> None:
        if len(payload) != size:
            raise PayloadError(f"{name} payload must be {size} bytes, got {len(payload)}")

    def _body(self, message_id: MessageId, payload: bytes) -> Body:
        m = MessageId
        if message_id is m.OBSERVATION:
            self._fixed(payload, 4 * self.observation_dim, "OBSERVATION")
            return Observation(np.frombuffer(payload, dtype="<f4").astype(np.float32))
        if message_id is m.ACTION:
            self._fixed(payload, 4 * self.action_dim, "ACTION")
            return Action(np.frombuffer(payload, dtype="<f4").astype(np.float32))
        if message_id is m.ACTION_DISCRETE:
            self._fixed(payload, 1, "ACTION_DISCRETE")
            return ActionDiscrete(payload[0])
        if message_id in (m.PING, m.READ_CALIBRATION, m.SAFE_STOP, m.POLICY_COMMIT):
            self._fixed(payload, 0, message_id.name)
            return Empty(message_id)
        if message_id is m.START_EPISODE:
            self._fixed(payload, StartEpisode._LAYOUT.size, "START_EPISODE")
            stop_ms, seed, flags = StartEpisode._LAYOUT.unpack(payload)
            return StartEpisode(stop_ms, seed if flags & 1 else None)
        if message_id is m.STREAM:
            self._fixed(payload, 1, "STREAM")
            if payload[0] > 1:
                raise PayloadError("STREAM.enabled must be 0 or 1")
            return Stream(bool(payload[0]))
        if message_id is m.CONFIGURE:
            self._fixed(payload, Configure._LAYOUT.size, "CONFIGURE")
            alpha, period = Configure._LAYOUT.unpack(payload)
            if not math.isfinite(alpha):
                raise PayloadError("CONFIGURE.filter_alpha must be finite")
            return Configure(alpha, period)
        if message_id in (m.WRITE_CALIBRATION, m.CALIBRATION):
            return CalibrationData(message_id, payload)
        if message_id is m.POLICY_BEGIN:
            self._fixed(payload, PolicyBegin._LAYOUT.size, "POLICY_BEGIN")
            return PolicyBegin(*PolicyBegin._LAYOUT.unpack(payload))
        if message_id is m.POLICY_CHUNK:
            if not 4 < len(payload) <= 4 + POLICY_CHUNK_MAX:
                raise PayloadError(f"POLICY_CHUNK carries 1 to {POLICY_CHUNK_MAX} bytes")
            (offset,) = struct.unpack_from("<I", payload)
            return PolicyChunk(offset, payload[4:])
        if message_id is m.MODE:
            self._fixed(payload, 1, "MODE")
            return Mode(ControlMode(payload[0]))
        if message_id is m.ACTION_TABLE:
            self._fixed(payload, 4 * self.discrete_actions, "ACTION_TABLE")
            deltas = np.frombuffer(payload, dtype="<f4").astype(float)
            if not np.all(np.isfinite(deltas)):
                raise PayloadError("ACTION_TABLE.command_deltas must be finite")
            return ActionTable(tuple(float(delta) for delta in deltas))
        if message_id is m.ACK:
            self._fixed(payload, Ack._LAYOUT.size, "ACK")
            acked, status, acked_seq, next_seq = Ack._LAYOUT.unpack(payload)
            return Ack(acked, AckStatus(status), acked_seq, next_seq)
        if message_id is m.SAFETY_TRIP:
            self._fixed(payload, 1, "SAFETY_TRIP")
            return SafetyTrip(payload[0])
        if message_id is m.ERROR:
            head = Error._LAYOUT.size
            if not head <= len(payload) <= head + Error.MAX_TEXT:
                raise PayloadError("ERROR payload length")
            code, offending, offending_seq = Error._LAYOUT.unpack_from(payload)
            text = payload[head:].decode("utf-8")
            return Error(ErrorCode(code), offending, offending_seq, text)
        raise PayloadError(f"no layout for {message_id.name}")  # pragma: no cover
