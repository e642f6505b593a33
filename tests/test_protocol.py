"""The wire protocol: table and enums agree, codec round trips, bad input is counted."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robotkit.mcu.core import SafetyFlag
from robotkit.protocol import (
    REJECT_REASONS,
    Ack,
    AckStatus,
    Action,
    ActionDiscrete,
    CalibrationData,
    CobsError,
    Codec,
    Configure,
    Empty,
    Error,
    ErrorCode,
    FrameSplitter,
    MessageId,
    Observation,
    RobotKind,
    SafetyTrip,
    StartEpisode,
    Stream,
    cobs_decode,
    cobs_encode,
    crc16,
    table,
)
from robotkit.protocol import messages as m
from robotkit.protocol.codec import PayloadError
from robotkit.protocol.tables import calibration_table, header_table, message_table

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"


def test_enums_match_the_table() -> None:
    t = table()
    assert {e["name"]: e["id"] for e in t["messages"]} == {x.name: x.value for x in MessageId}
    assert {e["name"]: e["id"] for e in t["robot_kinds"]} == {x.name: x.value for x in RobotKind}
    assert {e["name"]: e["id"] for e in t["ack_status"]} == {x.name: x.value for x in AckStatus}
    assert {e["name"]: e["id"] for e in t["error_codes"]} == {x.name: x.value for x in ErrorCode}
    assert t["version"] == m.PROTOCOL_VERSION
    assert t["packet"]["header_size"] == m.HEADER_SIZE
    assert t["packet"]["max_payload"] == m.MAX_PAYLOAD
    assert t["packet"]["max_packet_size"] == m.MAX_PACKET
    retired = {e["id"] for e in t["retired_messages"]}
    assert not retired & {x.value for x in MessageId}, "a retired id is in use again"


def test_topics_and_categories_match_the_table() -> None:
    for entry in table()["messages"]:
        message = MessageId[entry["name"]]
        assert m.TOPIC_OF[message] == entry["mqtt_topic"]
        assert (message in m.FROM_DEVICE) == (entry["direction"] == "device_to_host")
        assert (message in m.COMMANDS) == (entry["category"] == "command")
    for topic in table()["mqtt"]["topics"]:
        assert m.QOS_OF_TOPIC[topic["name"]] == topic["qos"]


def test_safety_bits_are_the_mcu_flags() -> None:
    bits = {e["name"]: 1 << e["bit"] for e in table()["safety_flags"]}
    assert bits == {flag.name: flag.value for flag in SafetyFlag if flag}


def test_header_offsets_are_contiguous() -> None:
    sizes = {"u8": 1, "u16": 2, "u32": 4, "u64": 8}
    offset = 0
    for field in table()["header"]:
        assert field["offset"] == offset, field["name"]
        offset += sizes[field["type"]]
    assert offset == m.HEADER_SIZE


def test_robot_dimensions_match_the_specs() -> None:
    from robotkit.robots import get_robot

    for entry in table()["robot_kinds"]:
        try:
            spec = get_robot(entry["robot"])
        except (ImportError, AttributeError):  # a robot whose spec is not written yet
            continue
        assert spec.observation_dim == entry["observation_dim"]
        assert spec.action_dim == entry["action_dim"]
        assert len(spec.discrete_actions) == entry["discrete_actions"]
        assert m.ROBOT_KIND_OF[spec.name] == entry["id"]


def test_docs_carry_the_rendered_tables() -> None:
    text = DOC.read_text("utf-8")
    for rendered in (header_table(), message_table(), calibration_table()):
        assert rendered in text, "docs/protocol.md drifted from messages.json: re-render it"


def test_crc16_check_value() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert int(table()["crc"]["check"], 16) == 0x29B1


def _crc16_bitwise(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE from its definition, one bit at a time."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_crc16_is_the_definition_on_any_bytes_and_start() -> None:
    rng = np.random.default_rng(0)
    for size in (0, 1, 2, 7, 64, 157, 300):
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        start = int(rng.integers(0, 1 << 16))
        assert crc16(data) == _crc16_bitwise(data)
        assert crc16(data, start) == _crc16_bitwise(data, start)
        assert crc16(memoryview(data)) == crc16(bytearray(data)) == _crc16_bitwise(data)


@pytest.mark.parametrize("size", [0, 1, 2, 253, 254, 255, 300, 600])
def test_cobs_round_trip(size: int) -> None:
    rng = np.random.default_rng(size)
    data = rng.integers(0, 4, size).astype(np.uint8).tobytes()  # many zeros
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


def test_cobs_known_vectors() -> None:
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    with pytest.raises(CobsError):
        cobs_decode(b"\x05\x11")


def test_frame_splitter_resyncs_after_garbage() -> None:
    splitter = FrameSplitter(max_frame=8)
    assert splitter.feed(b"\x01\x02") == []
    assert splitter.feed(b"\x03\x00\x04") == [b"\x01\x02\x03"]
    assert splitter.feed(b"\xff" * 20) == []  # too long: dropped
    assert splitter.feed(b"\x00\x00\x05\x06\x00") == [b"\x05\x06"]
    assert splitter.oversized == 1


BODIES = [
    Observation(np.arange(6, dtype=np.float32)),
    Action(np.array([0.25], dtype=np.float32)),
    ActionDiscrete(4),
    Empty(MessageId.PING),
    Empty(MessageId.READ_CALIBRATION),
    Empty(MessageId.SAFE_STOP),
    StartEpisode(2000, 7),
    StartEpisode(0, None),
    Stream(True),
    Configure(0.5, 25_000),
    CalibrationData(MessageId.WRITE_CALIBRATION, b"\x01\x01\x00\x00\xaa\xbb"),
    CalibrationData(MessageId.CALIBRATION, b""),
    Ack(MessageId.START_EPISODE, AckStatus.OK, 12, 40),
    SafetyTrip(int(SafetyFlag.SPIN)),
    Error(ErrorCode.BAD_ACTION, MessageId.ACTION, 9, "non-finite"),
]


@pytest.mark.parametrize("body", BODIES, ids=lambda b: type(b).__name__)
def test_round_trip(body: object) -> None:
    codec = Codec(RobotKind.PENDULUM)
    data = codec.encode(body, seq=5, ack_seq=4, device_time_us=2**40 + 3, safety=0x41)  # type: ignore[arg-type]
    packet = codec.decode(data)
    assert packet is not None
    assert packet.header.seq == 5
    assert packet.header.ack_seq == 4
    assert packet.header.device_time_us == 2**40 + 3
    assert packet.header.safety == 0x41
    assert packet.header.message_id == body.message_id  # type: ignore[attr-defined]
    assert packet.body.pack() == body.pack()  # type: ignore[attr-defined]
    assert codec.rejected_total == 0


def test_quadruped_observation_is_13_floats() -> None:
    codec = Codec(RobotKind.QUADRUPED)
    values = np.linspace(-1, 1, 13).astype(np.float32)
    packet = codec.decode(codec.encode(Observation(values), seq=1))
    assert packet is not None
    np.testing.assert_array_equal(packet.body.values, values)  # type: ignore[attr-defined]
    pendulum = Codec(RobotKind.PENDULUM)
    assert pendulum.decode(codec.encode(Observation(values), seq=1)) is None
    assert pendulum.rejected["wrong_robot"] == 1


def test_bytes_are_little_endian_as_documented() -> None:
    data = Codec(RobotKind.PENDULUM).encode(
        Action(np.array([1.0], dtype=np.float32)), seq=0x01020304
    )
    assert data[:4] == bytes([1, 1, 0x10, 0])
    assert data[4:8] == bytes([4, 3, 2, 1])
    assert data[8:12] == b"\xff\xff\xff\xff"
    assert data[20:22] == bytes([4, 0])
    assert data[24:28] == bytes.fromhex("0000803f")
    assert int.from_bytes(data[28:30], "little") == crc16(data[:28])


def _good() -> bytes:
    return Codec(RobotKind.PENDULUM).encode(Observation(np.zeros(6, np.float32)), seq=1)


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda b: b[:10], "truncated"),
        (lambda b: b[:-3], "truncated"),
        (lambda b: b + bytes(200), "oversized"),
        (lambda b: b + b"\x00", "bad_length"),
        (lambda b: bytes([m.PROTOCOL_VERSION + 1]) + b[1:], "wrong_version"),
        (lambda b: bytes([0]) + b[1:], "wrong_version"),
        (lambda b: b[:30] + bytes([b[30] ^ 0x10]) + b[31:], "bad_crc"),
        (lambda b: b[:20] + b"\xff\x00" + b[22:], "oversized"),
    ],
)
def test_damaged_packets_are_rejected_and_counted(damage: object, reason: str) -> None:
    codec = Codec(RobotKind.PENDULUM)
    assert codec.decode(damage(_good())) is None  # type: ignore[operator]
    assert codec.rejected[reason] == 1
    assert codec.rejected_total == 1


def _recrc(raw: bytes) -> bytes:
    return raw[:-2] + crc16(raw[:-2]).to_bytes(2, "little")


def test_bad_layouts_with_good_crc_are_rejected() -> None:
    codec = Codec(RobotKind.PENDULUM)
    good = bytearray(_good())
    unknown = bytearray(good)
    unknown[2] = 0x7E
    assert codec.decode(_recrc(bytes(unknown))) is None
    assert codec.rejected["unknown_message"] == 1
    short = codec.encode(Observation(np.zeros(5, np.float32)), seq=1)
    assert codec.decode(short) is None
    bad_enum = codec.encode(Ack(MessageId.PING, AckStatus.OK, 1, 1), seq=1)
    bad_enum = bad_enum[:25] + b"\x63" + bad_enum[26:]
    assert codec.decode(_recrc(bad_enum)) is None
    assert codec.rejected["bad_payload"] == 2


def test_random_bytes_never_crash() -> None:
    codec = Codec(RobotKind.PENDULUM)
    rng = np.random.default_rng(0)
    good = _good()
    accepted = 0
    for trial in range(3000):
        if trial % 3 == 0:
            data = rng.integers(0, 256, rng.integers(0, 200)).astype(np.uint8).tobytes()
        else:  # mutate a good packet: flip bytes, cut, extend
            raw = bytearray(good)
            for _ in range(rng.integers(1, 4)):
                raw[rng.integers(0, len(raw))] = rng.integers(0, 256)
            data = bytes(raw[: rng.integers(0, len(raw) + 1)]) if trial % 3 == 1 else bytes(raw)
            if trial % 5 == 0:
                data = _recrc(data) if len(data) > 2 else data  # valid CRC, bad content
        accepted += codec.decode(data) is not None
    assert codec.accepted == accepted
    assert codec.rejected_total + accepted == 3000
    assert set(codec.rejected) == set(REJECT_REASONS)


def test_random_serial_stream_never_crashes() -> None:
    from robotkit.devices.transports.serial import SerialFramer

    codec = Codec(RobotKind.PENDULUM)
    framer = SerialFramer()
    rng = np.random.default_rng(1)
    good = framer.frame(_good())
    received = 0
    for _ in range(300):
        garbage = rng.integers(0, 256, rng.integers(0, 400)).astype(np.uint8).tobytes()
        for packet in framer.feed(garbage + b"\x00" + good):
            received += codec.decode(packet) is not None
    assert received == 300
    assert framer.rejected_total + codec.rejected_total > 0


def test_protocol_and_remote_devices_import_light() -> None:
    """The protocol, the remote device and the CLI module import neither torch nor MuJoCo
    (nor paho or pyserial until a transport is opened)."""
    code = (
        "import sys, robotkit.protocol, robotkit.devices.remote, robotkit.calibration, "
        "robotkit.cli.device; "
        "print(sorted(m for m in ('torch', 'mujoco', 'paho', 'serial') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
    assert importlib.import_module("robotkit.protocol").table()["protocol"] == "robotkit"


# -- version 2: the on-board policy's messages ------------------------------------------------
def test_version_2_table_matches_the_enums() -> None:
    from robotkit.protocol import ControlMode

    t = table()
    assert (t["version"], t["min_version"]) == (m.PROTOCOL_VERSION, m.MIN_PROTOCOL_VERSION)
    assert t["version_history"][-1]["version"] == m.PROTOCOL_VERSION
    since = {e["name"]: e.get("since_version", 1) for e in t["messages"]}
    assert since == {x.name: v for x, v in m.SINCE_VERSION.items()}
    assert {e["name"]: e["id"] for e in t["control_modes"]} == {
        x.name: x.value for x in ControlMode
    }
    assert t["policy_transfer"]["chunk_max_bytes"] == m.POLICY_CHUNK_MAX


def test_policy_messages_round_trip_and_are_stamped_2() -> None:
    from robotkit.protocol import ControlMode, Mode, PolicyBegin, PolicyChunk

    codec = Codec(RobotKind.PENDULUM)
    for body in [
        PolicyBegin(4096, 0xDEADBEEF),
        PolicyChunk(240, bytes(range(120))),
        Empty(MessageId.POLICY_COMMIT),
        Mode(ControlMode.ONBOARD),
    ]:
        data = codec.encode(body, seq=9)
        assert data[0] == 2
        packet = codec.decode(data)
        assert packet is not None and packet.body == body
    assert codec.encode(Empty(MessageId.PING), seq=1)[0] == 1  # version 1 peers read it
    with pytest.raises(PayloadError):
        codec.encode(PolicyChunk(0, bytes(125)), seq=1)


def test_a_version_2_stamp_on_a_version_1_message_is_read() -> None:
    raw = bytearray(_good())
    raw[0] = 2
    codec = Codec(RobotKind.PENDULUM)
    assert codec.decode(_recrc(bytes(raw))) is not None


def test_a_version_1_packet_cannot_carry_a_policy_message() -> None:
    from robotkit.protocol import ControlMode, Mode

    raw = bytearray(Codec(RobotKind.PENDULUM).encode(Mode(ControlMode.HOST), seq=1))
    raw[0] = 1
    codec = Codec(RobotKind.PENDULUM)
    assert codec.decode(_recrc(bytes(raw))) is None
    assert codec.rejected["unknown_message"] == 1
