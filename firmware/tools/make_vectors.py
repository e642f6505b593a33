"""Write the shared MCU test vectors (tests/vectors/*.json) that firmware and Python both run.

The scenarios (inputs) are written here by hand, and so are the decisions that matter (which
safety bit, which set point); the Python MCU fills in the remaining numbers, and this script
refuses to write a file where Python disagrees with a hand-written expectation. Once
written, the JSON files are the spec: ``tests/test_vectors.py`` runs them against
``robotkit.mcu`` and the firmware's native tests run them against ``firmware/lib``.

    python firmware/tools/make_vectors.py          # rewrite tests/vectors/*.json
    python firmware/tools/make_vectors.py --check  # exit 1 if a file would change
"""

from __future__ import annotations

import argparse
import json
import math
import random
import struct
import sys
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from robotkit.calibration import (
    MIN_RECORD_VERSION,
    RECORD_VERSION,
    CalibrationError,
    CalibrationRecord,
    calibration_fields,
)
from robotkit.mcu import (
    CommandWatchdog,
    ExponentialFilter,
    PendulumMcu,
    PendulumMcuConfig,
    SafetyFlag,
    counts_to_angle,
    wrapped_count_delta,
)
from robotkit.mcu.core import StreamScheduler
from robotkit.mcu.quadruped import QuadrupedMcu, QuadrupedMcuConfig
from robotkit.protocol import (
    ROBOT_KIND_OF,
    Ack,
    AckStatus,
    Action,
    ActionDiscrete,
    ActionTable,
    CalibrationData,
    Codec,
    Configure,
    ControlMode,
    Empty,
    Error,
    ErrorCode,
    FrameSplitter,
    MessageId,
    Mode,
    Observation,
    PolicyBegin,
    PolicyChunk,
    RobotKind,
    SafetyTrip,
    StartEpisode,
    Stream,
    cobs_encode,
    crc16,
)
from robotkit.robots.pendulum import PENDULUM

VECTORS = Path(__file__).resolve().parents[2] / "tests" / "vectors"
TOLERANCE = 1e-9
"""Absolute tolerance for real numbers (both sides compute in double in the same order)."""

Json = dict[str, Any]


def filter_vectors() -> Json:
    cases = []
    for name, alpha, initial, inputs in [
        ("step_quarter", 0.25, 0.0, [1.0] * 10),
        ("pass_through", 1.0, 0.3, [0.5, -1.0, 0.25]),
        ("half_towards", 0.5, 0.0, [0.8, 0.8, 0.8, 0.8]),
        ("reverse", 0.1, -0.5, [1.0, 1.0, -1.0, 0.0, 0.0]),
    ]:
        smoothing = ExponentialFilter(alpha, initial)
        outputs = [smoothing.update(u) for u in inputs]
        cases.append(
            {"name": name, "alpha": alpha, "initial": initial, "inputs": inputs, "outputs": outputs}
        )
    assert cases[2]["outputs"] == [0.4, 0.6000000000000001, 0.7000000000000001, 0.75]
    return {"tolerance": TOLERANCE, "cases": cases}


def encoder_vectors() -> Json:
    deltas = []
    for previous, current, counts, expected in [
        (0, 1, 1024, 1),
        (1020, 4, 1024, 8),
        (4, 1020, 1024, -8),
        (0, 512, 1024, 512),  # exactly half a turn counts as forward
        (512, 0, 1024, 512),
        (0, 513, 1024, -511),
        (1023, 0, 1024, 1),
        (5, 5, 1024, 0),
        (0, 2047, 1024, -1),  # readings outside one revolution still wrap
        (0, 3, 4, -1),
    ]:
        assert wrapped_count_delta(previous, current, counts) == expected
        deltas.append(
            {"previous": previous, "current": current, "counts": counts, "delta": expected}
        )
    angles = []
    for count, counts in [
        (0, 1024),
        (256, 1024),
        (512, 1024),
        (513, 1024),
        (768, 1024),
        (1023, 1024),
        (1024, 1024),
        (-1, 1024),
        (2000, 4096),
    ]:
        angles.append({"count": count, "counts": counts, "angle": counts_to_angle(count, counts)})
    assert angles[2]["angle"] == math.pi  # (-pi, pi]: half a turn is +pi
    return {"tolerance": TOLERANCE, "wrapped_count_delta": deltas, "counts_to_angle": angles}


def watchdog_vectors() -> Json:
    cases = []

    def case(name: str, timeout_us: int, script: list[tuple[str, int, bool | None]]) -> None:
        watchdog = CommandWatchdog(timeout_us)
        events: list[Json] = []
        for op, t, expected in script:
            if op == "feed":
                watchdog.feed(t)
                events.append({"op": "feed", "t": t})
            else:
                assert watchdog.expired(t) == expected, (name, t)
                events.append({"op": "check", "t": t, "expired": expected})
        cases.append({"name": name, "timeout_us": timeout_us, "events": events})

    case("never_before_first_action", 100_000, [("check", 0, False), ("check", 10**9, False)])
    case(
        "strictly_after_timeout",
        100_000,
        [("feed", 1_000, None), ("check", 101_000, False), ("check", 101_001, True)],
    )
    case(
        "feeding_restarts",
        500_000,
        [
            ("feed", 0, None),
            ("check", 400_000, False),
            ("feed", 450_000, None),
            ("check", 900_000, False),
            ("check", 950_001, True),
            ("feed", 960_000, None),
            ("check", 960_001, False),
        ],
    )
    case("time_backwards", 1_000, [("feed", 50_000, None), ("check", 10_000, False)])
    return {"cases": cases}


def scheduler_vectors() -> Json:
    cases: list[Json] = []
    for name, period, times in [
        ("on_time", 25_000, [0, 10_000, 25_000, 49_999, 50_000, 75_000]),
        ("late_keeps_phase", 25_000, [0, 26_000, 50_000, 51_000, 75_500]),
        ("stall_skips_slots", 25_000, [0, 25_000, 130_000, 140_000, 155_000, 155_001]),
        ("time_backwards", 25_000, [100_000, 50_000, 125_000]),
    ]:
        scheduler = StreamScheduler(period)
        ticks = []
        for t in times:
            due = scheduler.due(t)
            ticks.append(
                {
                    "t": t,
                    "due": due,
                    "next_due_us": scheduler.next_due_us,
                    "missed": scheduler.missed,
                }
            )
        cases.append({"name": name, "period_us": period, "ticks": ticks})
    stall = cases[2]["ticks"]
    assert [tick["due"] for tick in stall] == [True, True, True, False, True, False]
    assert stall[2]["missed"] == 3 and stall[2]["next_due_us"] == 155_000
    return {"cases": cases}


class PendulumScript:
    """Runs a scenario on the Python MCU and records inputs and outputs as vector steps."""

    def __init__(self, name: str, **config: Any) -> None:
        self.name = name
        self.config = PendulumMcuConfig(**config)
        self.mcu = PendulumMcu(self.config)
        self.steps: list[Json] = []

    def action(self, t: int, value: float) -> float:
        step: Json = {"op": "action", "t": t, "value": value}
        return self._record_action(step, lambda: self.mcu.on_action(value, t))

    def discrete(self, t: int, index: int) -> float:
        step: Json = {"op": "discrete", "t": t, "index": index}
        return self._record_action(step, lambda: self.mcu.on_discrete_action(index, t))

    def _record_action(self, step: Json, apply: Callable[[], float]) -> float:
        """Record the set point an action produced, or that the MCU rejected it."""
        try:
            step["set_point"] = apply()
            step["rejected"] = False
        except ValueError:
            step["set_point"] = self.mcu.filter.value
            step["rejected"] = True
        self.steps.append(step)
        return float(step["set_point"])

    def tick(self, t: int, encoder: int, arm: int) -> tuple[tuple[float, ...], SafetyFlag]:
        out = self.mcu.tick(t, encoder, arm)
        self.steps.append(
            {
                "op": "tick",
                "t": t,
                "encoder": encoder,
                "arm": arm,
                "observation": list(out.observation),
                "servo_command": out.servo_command,
                "safety": int(out.safety),
            }
        )
        return out.observation, out.safety

    def stop(self, arm: int) -> float:
        set_point = self.mcu.stop_servo(arm)
        self.steps.append({"op": "stop", "arm": arm, "set_point": set_point})
        return set_point

    def release(self, t: int) -> None:
        self.mcu.release_servo(t)
        self.steps.append({"op": "release", "t": t})

    def record(self) -> Json:
        return {"name": self.name, "config": asdict(self.config), "steps": self.steps}


MID = 2048
F = SafetyFlag


def pendulum_scenarios() -> list[Callable[[], PendulumScript]]:
    def filter_towards_command() -> PendulumScript:
        s = PendulumScript("filter_towards_command", filter_alpha=0.5)
        assert [s.action(1000 * k, 0.8) for k in range(4)] == [
            0.4,
            0.6000000000000001,
            0.7000000000000001,
            0.75,
        ]
        assert s.tick(5000, 0, MID)[1] == F.NONE
        return s

    def arm_soft_limit() -> PendulumScript:
        s = PendulumScript("arm_soft_limit", filter_alpha=1.0)
        assert s.action(0, 1.0) == 0.9
        assert s.tick(1000, 512, MID)[1] == F.ARM_LIMIT
        assert s.tick(2000, 512, MID)[1] == F.NONE  # reported once, with the next tick
        assert s.action(3000, -2.0) == -0.9
        assert math.isclose(s.action(4000, 0.5), 0.5)
        assert s.tick(5000, 512, MID)[1] == F.ARM_LIMIT
        return s

    def filtered_approach_to_limit() -> PendulumScript:
        s = PendulumScript("filtered_approach_to_limit", filter_alpha=0.5)
        points = [s.action(k * 25_000, 1.0) for k in range(5)]
        assert points == [0.5, 0.75, 0.875, 0.9, 0.9]
        s.tick(130_000, 0, MID)
        return s

    def spin_exactly_two_rev_s() -> PendulumScript:
        s = PendulumScript("spin_exactly_two_rev_s", filter_alpha=1.0)
        s.action(0, 0.3)
        s.tick(0, 0, 3000)
        obs, safety = s.tick(125_000, 256, 3000)  # a quarter turn in 125 ms = 2.0 rev/s
        assert obs[2] == 2.0 and safety == F.SPIN
        held = s.mcu.filter.value
        assert held == s.mcu.arm_counts_to_angle(3000) / (math.pi / 2)
        for k, value in enumerate([-1.0, 1.0, 0.0, 0.7]):  # the safety loop wins
            assert s.action(126_000 + k, value) == held
        assert s.discrete(127_000, 4) == held
        assert s.tick(250_000, 256 + 10, 3000)[1] == F.NONE
        assert s.action(251_000, -0.7) == -0.7
        return s

    def spin_just_below() -> PendulumScript:
        s = PendulumScript("spin_just_below")
        s.tick(0, 0, MID)
        obs, safety = s.tick(125_000, 255, MID)
        assert obs[2] < 2.0 and safety == F.NONE
        return s

    def spin_backwards_across_wrap() -> PendulumScript:
        s = PendulumScript("spin_backwards_across_wrap")
        s.tick(0, 0, MID)
        obs, safety = s.tick(100_000, 768, MID)  # -256 counts
        assert obs[2] == -2.5 and safety == F.SPIN
        return s

    def wrap_around_velocities() -> PendulumScript:
        s = PendulumScript("wrap_around_velocities")
        s.tick(0, 1020, MID)
        assert s.tick(50_000, 4, MID)[0][2] == 8 / 1024 / 0.05
        assert s.tick(100_000, 1020, MID)[0][2] == -8 / 1024 / 0.05
        s.tick(125_000, 1023, 2100)
        s.tick(150_000, 0, 2000)
        s.tick(150_000, 1, 2000)  # time did not advance: zero velocities
        s.tick(140_000, 2, 2000)  # time ran backwards: zero velocities
        s.tick(165_000, 10, 4095)
        s.tick(190_000, 10, 9000)  # ADC readings clamp to the ADC's range
        s.tick(215_000, 10, -5)
        return s

    def watchdog_holds_servo() -> PendulumScript:
        s = PendulumScript("watchdog_holds_servo", filter_alpha=1.0, watchdog_timeout_us=100_000)
        s.action(0, 0.3)
        assert s.tick(50_000, 0, 2500)[1] == F.NONE
        assert s.tick(100_000, 0, 2600)[1] == F.NONE  # exactly the timeout: not yet
        obs, safety = s.tick(100_001, 0, 2700)
        assert safety == F.WATCHDOG
        held = s.mcu.arm_counts_to_angle(2700) / (math.pi / 2)
        assert obs[5] == held  # the servo stops where the arm is
        assert s.tick(150_000, 0, 2650)[1] == F.WATCHDOG  # and stays stopped, reported
        assert s.mcu.filter.value == held
        assert s.action(160_000, -0.4) == -0.4  # an action ends the hold
        assert s.tick(170_000, 0, 2650)[1] == F.NONE
        return s

    def watchdog_not_before_first_action() -> PendulumScript:
        s = PendulumScript("watchdog_not_before_first_action", watchdog_timeout_us=100_000)
        for k in range(4):
            assert s.tick(k * 5_000_000, 0, MID)[1] == F.NONE
        return s

    def servo_stop_between_episodes() -> PendulumScript:
        s = PendulumScript(
            "servo_stop_between_episodes", filter_alpha=0.5, watchdog_timeout_us=100_000
        )
        s.action(0, 0.6)
        held = s.stop(1500)
        assert held == s.mcu.arm_counts_to_angle(1500) / (math.pi / 2)
        assert s.action(10_000, 1.0) == held  # ignored during the pause
        for k in range(1, 5):  # a 2 s pause: no watchdog trip, SERVO_STOP reported
            assert s.tick(k * 500_000, 100 * k, 1500)[1] == F.SERVO_STOP
        s.release(2_000_000)
        assert s.tick(2_050_000, 500, 1500)[1] == F.NONE  # release fed the watchdog
        assert s.action(2_060_000, held + 0.2) == held + 0.1
        return s

    def hold_beyond_soft_limit() -> PendulumScript:
        s = PendulumScript("hold_beyond_soft_limit")
        assert s.stop(4095) == 0.9
        assert s.tick(1000, 0, 4095)[1] == F.ARM_LIMIT | F.SERVO_STOP
        s.release(2000)
        assert s.stop(0) == -0.9
        return s

    def spin_hold_beyond_soft_limit() -> PendulumScript:
        s = PendulumScript("spin_hold_beyond_soft_limit", filter_alpha=1.0)
        s.action(0, 0.85)
        s.tick(0, 0, 4000)
        obs, safety = s.tick(50_000, 200, 4000)
        assert safety == F.SPIN | F.ARM_LIMIT and obs[5] == 0.9
        return s

    def discrete_actions() -> PendulumScript:
        s = PendulumScript("discrete_actions", filter_alpha=1.0)
        assert s.discrete(0, 4) == 0.5
        assert s.discrete(1, 1) == 0.4
        assert s.discrete(2, 2) == 0.4
        for k in range(6):
            s.discrete(3 + k, 4)
        assert s.mcu.filter.value == 0.9  # the soft limit also caps the raw command
        assert s.discrete(10, 0) == 0.4
        s.discrete(11, 5)
        s.discrete(12, -1)
        assert [step["rejected"] for step in s.steps[-2:]] == [True, True]
        s.tick(20, 0, MID)
        return s

    def discrete_filtered() -> PendulumScript:
        s = PendulumScript("discrete_filtered", filter_alpha=0.5)
        for k, index in enumerate([4, 4, 3, 2, 0, 0, 1, 1, 1]):
            s.discrete(k * 60_000, index)
        s.tick(600_000, 0, MID)
        return s

    def non_finite_actions() -> PendulumScript:
        s = PendulumScript("non_finite_actions", filter_alpha=1.0, watchdog_timeout_us=100_000)
        s.action(0, 0.25)
        for k, value in enumerate([math.nan, math.inf, -math.inf]):
            assert s.action(50_000 + k, value) == 0.25
        assert all(step["rejected"] for step in s.steps[1:])
        # a refused action does not feed the watchdog
        assert s.tick(100_001, 0, MID)[1] == F.WATCHDOG
        return s

    def random_walk() -> PendulumScript:
        """Actions, spins, pauses and silences in a seeded random order."""
        s = PendulumScript("random_walk", filter_alpha=0.3, watchdog_timeout_us=80_000)
        rng = random.Random(6)
        t, encoder, arm = 0, rng.randrange(1024), MID
        for _ in range(300):
            t += rng.choice([0, 1, 999, 25_000, 25_000, 60_000, 90_000])
            kind = rng.random()
            if kind < 0.35:
                s.action(t, rng.uniform(-1.3, 1.3))
            elif kind < 0.45:
                s.discrete(t, rng.randrange(-1, 6))
            elif kind < 0.48:
                s.stop(arm)
            elif kind < 0.51:
                s.release(t)
            else:
                encoder = (encoder + rng.choice([0, 3, -7, 40, -90, 300, 511, 512])) % 1024
                arm = min(4095, max(0, arm + rng.randrange(-400, 401)))
                s.tick(t, encoder, arm)
        flags = {step["safety"] for step in s.steps if step["op"] == "tick"}
        for flag in (F.SPIN, F.WATCHDOG, F.SERVO_STOP, F.ARM_LIMIT):
            assert any(bits & flag for bits in flags), flag
        return s

    return [
        filter_towards_command,
        arm_soft_limit,
        filtered_approach_to_limit,
        spin_exactly_two_rev_s,
        spin_just_below,
        spin_backwards_across_wrap,
        wrap_around_velocities,
        watchdog_holds_servo,
        watchdog_not_before_first_action,
        servo_stop_between_episodes,
        hold_beyond_soft_limit,
        spin_hold_beyond_soft_limit,
        discrete_actions,
        discrete_filtered,
        non_finite_actions,
        random_walk,
    ]


def _packet(
    kind: int,
    message_id: int,
    payload: bytes,
    version: int = 1,
    length: int | None = None,
    seq: int = 7,
) -> bytes:
    """A raw packet with a valid CRC, for the malformed cases the codec cannot write."""
    size = len(payload) if length is None else length
    body = struct.pack("<BBBBIIQHH", version, kind, message_id, 0, seq, 0xFFFF_FFFF, 123, size, 0)
    body += payload
    return body + crc16(body).to_bytes(2, "little")


def _body_fields(body: Any) -> Json:
    fields: Json = {}
    if isinstance(body, Observation | Action):
        fields["values"] = [float(v) for v in np.asarray(body.values, dtype=np.float32)]
    if isinstance(body, ActionTable):
        fields["values"] = [float(v) for v in np.asarray(body.command_deltas, dtype=np.float32)]
    return fields


def codec_vectors() -> Json:
    """Packets written by the Python codec (robotkit.protocol): both decoders must agree."""
    pendulum = Codec(RobotKind.PENDULUM)
    quadruped = Codec(RobotKind.QUADRUPED)
    valid: list[Json] = []

    def add(
        name: str,
        codec: Codec,
        body: Any,
        seq: int,
        ack_seq: int = 0xFFFF_FFFF,
        time_us: int = 0,
        safety: int = 0,
    ) -> bytes:
        data = codec.encode(body, seq=seq, ack_seq=ack_seq, device_time_us=time_us, safety=safety)
        decoded = codec.decode(data)
        assert decoded is not None, name
        valid.append(
            {
                "name": name,
                "kind": int(codec.kind),
                "message_id": int(body.message_id),
                "seq": seq,
                "ack_seq": ack_seq,
                "device_time_us": time_us,
                "safety": safety,
                "payload": body.pack().hex(),
                "packet": data.hex(),
                "frame": (cobs_encode(data) + b"\x00").hex(),
                **_body_fields(body),
            }
        )
        return data

    obs = np.array([0.5, -0.866, 1.25, -0.3, 4.5, 0.125], dtype=np.float32)
    add("observation", pendulum, Observation(obs), 1, 0, 2_000_123, int(SafetyFlag.SPIN))
    add("observation_no_ack", pendulum, Observation(np.zeros(6, np.float32)), 2)
    add("observation_wraps", pendulum, Observation(obs), 0xFFFF_FFFF, 0xFFFF_FFFE, 2**63 + 5, 0x7F)
    add("action", pendulum, Action(np.array([-0.25], np.float32)), 3, time_us=99)
    add("action_nan", pendulum, Action(np.array([math.nan], np.float32)), 4)  # MCU refuses it
    add("action_discrete", pendulum, ActionDiscrete(4), 5)
    add("action_discrete_out_of_range", pendulum, ActionDiscrete(9), 6)  # MCU refuses it
    add("ping", pendulum, Empty(MessageId.PING), 7)
    add("start_episode", pendulum, StartEpisode(2000, 42), 8)
    add("start_episode_unseeded", pendulum, StartEpisode(1500, None), 9)
    add("stream_on", pendulum, Stream(True), 10)
    add("stream_off", pendulum, Stream(False), 11)
    add("configure", pendulum, Configure(0.25, 25_000), 12)
    add("read_calibration", pendulum, Empty(MessageId.READ_CALIBRATION), 13)
    record = CalibrationRecord.default("pendulum").replace(encoder_offset_counts=12.0)
    add(
        "write_calibration",
        pendulum,
        CalibrationData(MessageId.WRITE_CALIBRATION, record.to_bytes()),
        14,
    )
    add("safe_stop", pendulum, Empty(MessageId.SAFE_STOP), 15)
    add("ack", pendulum, Ack(int(MessageId.START_EPISODE), AckStatus.OK, 8, 100), 16)
    add("ack_busy", pendulum, Ack(int(MessageId.CONFIGURE), AckStatus.BUSY, 9, 101), 17)
    add("safety_trip", pendulum, SafetyTrip(int(SafetyFlag.WATCHDOG)), 18)
    add("error", pendulum, Error(ErrorCode.BAD_ACTION, int(MessageId.ACTION), 4, "non-finite"), 19)
    add("error_utf8", pendulum, Error(ErrorCode.INTERNAL, 0, 0, "θ ω — ok"), 20)
    add("error_max_text", pendulum, Error(ErrorCode.BAD_PACKET, 0, 0, "x" * 64), 21)
    add("calibration", pendulum, CalibrationData(MessageId.CALIBRATION, record.to_bytes()), 22)
    add(
        "quadruped_observation",
        quadruped,
        Observation(np.linspace(-1, 1, 13, dtype=np.float32)),
        23,
        22,
        5_000_000,
    )
    add("quadruped_action", quadruped, Action(np.linspace(-1, 1, 8, dtype=np.float32)), 24)
    zeros = add("zeros_in_payload", pendulum, Observation(np.zeros(6, np.float32)), 256)
    assert 0 in zeros
    # version 2: the on-board policy's messages (stamped 2; every other message stays 1)
    begun = add("policy_begin", pendulum, PolicyBegin(1_234, 0xCBF4_3926), 30)
    assert begun[0] == 2 and valid[0]["packet"][:2] == "01"
    add("policy_chunk", pendulum, PolicyChunk(0, b"RKPL" + bytes(range(116))), 31)
    add("policy_chunk_one_byte", pendulum, PolicyChunk(0xFFFF_FFFF, b"\x00"), 32)
    add("policy_commit", pendulum, Empty(MessageId.POLICY_COMMIT), 33)
    add("mode_onboard", pendulum, Mode(ControlMode.ONBOARD), 34)
    add("mode_host", quadruped, Mode(ControlMode.HOST), 35)
    add(
        "ack_bad_policy",
        pendulum,
        Ack(int(MessageId.POLICY_COMMIT), AckStatus.BAD_POLICY, 33, 1),
        36,
    )
    add("error_policy", pendulum, Error(ErrorCode.POLICY_WRONG_ROBOT, 0x29, 33, "wrong robot"), 37)
    add("error_no_policy", pendulum, Error(ErrorCode.NO_POLICY, 0x2A, 34, "no policy loaded"), 38)
    # version 3: the discrete action table (stamped 3)
    steps = tuple(action.command_delta for action in PENDULUM.discrete_actions)
    tabled = add("action_table", pendulum, ActionTable(steps), 39)
    assert tabled[0] == 3
    add("action_table_out_of_range", pendulum, ActionTable((-1.5, -0.1, 0.0, 0.1, 1.5)), 40)
    add("action_table_quadruped", quadruped, ActionTable(()), 41)  # the board says bad_value

    rejected: list[Json] = []

    def reject(name: str, data: bytes, codec: Codec = pendulum) -> None:
        before = dict(codec.rejected)
        assert codec.decode(data) is None, name
        (reason,) = [r for r in codec.rejected if codec.rejected[r] != before[r]]
        rejected.append(
            {"name": name, "kind": int(codec.kind), "packet": data.hex(), "reason": reason}
        )

    good = pendulum.encode(Action(np.array([0.5], np.float32)), seq=1)
    reject("empty", b"")
    reject("header_only", good[:24])
    reject("one_short", good[:-1])
    reject("truncated_payload", _packet(1, 0x10, b"\x00\x00", length=4))
    reject("too_long", bytes(200))
    reject("wrong_version", _packet(1, 0x10, bytes(4), version=4))
    reject("wrong_version_0", _packet(1, 0x20, b"", version=0))
    reject("wrong_version_first", bytes([0]) * 30)
    reject("length_over_max", _packet(1, 0x10, b"", length=129))
    reject("byte_after_crc", good + b"\x00")
    flipped = bytearray(good)
    flipped[26] ^= 0x01
    reject("bad_crc_payload", bytes(flipped))
    flipped = bytearray(good)
    flipped[-1] ^= 0x80
    reject("bad_crc_stored", bytes(flipped))
    reject("wrong_robot", quadruped.encode(Action(np.zeros(8, np.float32)), seq=1))
    reject("wrong_robot_kind_0", _packet(0, 0x10, bytes(4)))
    reject("unknown_message", _packet(1, 0x7F, b""))
    reject("unknown_message_0", _packet(1, 0x00, b""))
    reject("action_short", _packet(1, 0x10, bytes(3)))
    reject("action_quadruped_size", _packet(1, 0x10, bytes(32)))
    reject("observation_size", _packet(1, 0x01, bytes(20)))
    reject("discrete_empty", _packet(1, 0x11, b""))
    reject("ping_with_payload", _packet(1, 0x20, b"\x01"))
    reject("start_episode_short", _packet(1, 0x21, bytes(8)))
    reject("stream_two", _packet(1, 0x22, b"\x02"))
    reject("configure_nan", _packet(1, 0x23, struct.pack("<fI", math.nan, 0)))
    reject("configure_inf", _packet(1, 0x23, struct.pack("<fI", math.inf, 0)))
    reject("ack_bad_status", _packet(1, 0x30, struct.pack("<BBII", 0x21, 9, 1, 1)))
    reject("safety_trip_long", _packet(1, 0x31, b"\x01\x02"))
    reject("error_short", _packet(1, 0x32, bytes(5)))
    reject("error_code_0", _packet(1, 0x32, struct.pack("<BBI", 0, 0, 0)))
    reject("error_bad_utf8", _packet(1, 0x32, struct.pack("<BBI", 1, 0, 0) + b"\xff"))
    reject("error_surrogate", _packet(1, 0x32, struct.pack("<BBI", 1, 0, 0) + b"\xed\xa0\x80"))
    reject("error_overlong", _packet(1, 0x32, struct.pack("<BBI", 1, 0, 0) + b"\xc0\x80"))
    reject("error_cut_char", _packet(1, 0x32, struct.pack("<BBI", 1, 0, 0) + "θ".encode()[:1]))
    reject("error_text_65", _packet(1, 0x32, struct.pack("<BBI", 1, 0, 0) + b"y" * 65))
    # a version 1 packet cannot name a version 2 message
    reject("policy_begin_as_version_1", _packet(1, 0x27, bytes(8), version=1))
    reject("mode_as_version_1", _packet(1, 0x2A, b"\x01", version=1))
    reject("policy_begin_short", _packet(1, 0x27, bytes(7), version=2))
    reject("policy_chunk_no_data", _packet(1, 0x28, bytes(4), version=2))
    reject("policy_chunk_121_bytes", _packet(1, 0x28, bytes(125), version=2))
    reject("policy_commit_with_payload", _packet(1, 0x29, b"\x00", version=2))
    reject("mode_two", _packet(1, 0x2A, b"\x02", version=2))
    reject("mode_empty", _packet(1, 0x2A, b"", version=2))
    reject("ack_status_5", _packet(1, 0x30, struct.pack("<BBII", 0x29, 5, 1, 1), version=2))
    reject("error_code_15", _packet(1, 0x32, struct.pack("<BBI", 15, 0, 0), version=2))
    table_payload = struct.pack("<5f", -0.5, -0.1, 0.0, 0.1, 0.5)
    reject("action_table_as_version_2", _packet(1, 0x2B, table_payload, version=2))
    reject("action_table_four_steps", _packet(1, 0x2B, table_payload[:16], version=3))
    with_nan = table_payload[:16] + struct.pack("<f", math.nan)
    reject("action_table_nan", _packet(1, 0x2B, with_nan, version=3))
    reject("action_table_quadruped_steps", _packet(2, 0x2B, table_payload, version=3), quadruped)

    cobs = []
    for data in [
        b"",
        b"\x00",
        b"\x00\x00",
        b"\x11\x22\x00\x33",
        b"\x11\x00",
        bytes(range(1, 255)),
        bytes(range(1, 256)),
        bytes([1] * 254) + b"\x00",
        bytes([7] * 600),
    ]:
        cobs.append({"data": data.hex(), "encoded": cobs_encode(data).hex()})

    splitter = FrameSplitter(157)
    stream = (
        b"\x00"
        + bytes.fromhex(valid[0]["frame"])
        + b"garbage"
        + b"\x00\x00"
        + bytes([5] * 300)
        + b"\x00"
        + bytes.fromhex(valid[3]["frame"])
    )
    frames = splitter.feed(stream)
    assert splitter.oversized == 1 and len(frames) == 3
    split = {
        "stream": stream.hex(),
        "frames": [f.hex() for f in frames],
        "oversized": splitter.oversized,
    }

    crc = [
        {"data": b"123456789".hex(), "crc": crc16(b"123456789")},
        {"data": "", "crc": crc16(b"")},
        {"data": bytes(range(256)).hex(), "crc": crc16(bytes(range(256)))},
    ]
    assert crc[0]["crc"] == 0x29B1
    return {"valid": valid, "rejected": rejected, "cobs": cobs, "splitter": split, "crc": crc}


def _f32(record: CalibrationRecord) -> list[float]:
    """The values as the record carries them (float32)."""
    return [float(np.float32(v)) for v in record.values.values()]


def calibration_vectors() -> Json:
    """Records written and checked by robotkit.calibration."""
    good = []
    for robot in ("pendulum", "quadruped"):
        default = CalibrationRecord.default(robot)
        good.append(
            {
                "robot": robot,
                "values": _f32(default),
                "record": default.to_bytes().hex(),
            }
        )
    tuned = CalibrationRecord.default("pendulum").replace(
        encoder_offset_counts=517.0,
        arm_center_counts=2010.25,
        servo_trim=-0.03,
        servo_direction=-1.0,
    )
    good.append(
        {
            "robot": "pendulum",
            "values": _f32(tuned),
            "record": tuned.to_bytes().hex(),
        }
    )
    turned = CalibrationRecord.default("quadruped").replace(
        servo_trim_2=0.0625, imu_pitch_offset_rad=-0.02, servo_direction_2=-1.0, servo_gain_5=0.875
    )
    good.append({"robot": "quadruped", "values": _f32(turned), "record": turned.to_bytes().hex()})
    # Records of an older version: read with the fields they had, the rest at their defaults;
    # written back at the current version.
    upgraded = []
    for old in (tuned, turned):
        fields = calibration_fields(old.robot, MIN_RECORD_VERSION)
        values = [old.values[name] for name, _ in fields]
        body = struct.pack("<BBBB", MIN_RECORD_VERSION, ROBOT_KIND_OF[old.robot], len(values), 0)
        body += struct.pack(f"<{len(values)}f", *values)
        data = body + crc16(body).to_bytes(2, "little")
        record = CalibrationRecord.from_bytes(data, old.robot)
        upgraded.append(
            {
                "robot": old.robot,
                "version": MIN_RECORD_VERSION,
                "record": data.hex(),
                "values": _f32(record),
                "encoded": record.to_bytes().hex(),
            }
        )
    bad = []

    def refuse(name: str, data: bytes, robot: str, reason: str) -> None:
        try:
            CalibrationRecord.from_bytes(data, robot)
        except CalibrationError:
            bad.append({"name": name, "robot": robot, "record": data.hex(), "reason": reason})
            return
        raise AssertionError(f"{name} was accepted")

    record = tuned.to_bytes()

    def recrc(body: bytes) -> bytes:
        return body + crc16(body).to_bytes(2, "little")

    refuse("too_short", record[:5], "pendulum", "too_short")
    refuse("bad_crc", record[:-1] + bytes([record[-1] ^ 1]), "pendulum", "bad_crc")
    refuse("truncated", record[:-3] + record[-2:], "pendulum", "bad_crc")
    newer = bytes([RECORD_VERSION + 1])
    refuse("bad_version", recrc(newer + record[1:-2]), "pendulum", "bad_version")
    refuse("version_0", recrc(b"\x00" + record[1:-2]), "pendulum", "bad_version")
    short = turned.to_bytes()  # a current-version quadruped record with the old count
    refuse("old_count", recrc(short[:2] + b"\x0a" + short[3 : 4 + 40]), "quadruped", "bad_count")
    refuse("wrong_robot", record, "quadruped", "wrong_robot")
    refuse("bad_count", recrc(record[:2] + b"\x04" + record[3:-6]), "pendulum", "bad_count")
    refuse(
        "extra_value",
        recrc(record[:2] + b"\x05" + record[3:-2] + bytes(4)),
        "pendulum",
        "bad_count",
    )
    nan = struct.pack("<f", math.nan)
    refuse("not_finite", recrc(record[:4] + nan + record[8:-2]), "pendulum", "not_finite")
    return {"good": good, "upgraded": upgraded, "bad": bad}


def pendulum_vectors() -> Json:
    table = [action.command_delta for action in PENDULUM.discrete_actions]
    return {
        "tolerance": TOLERANCE,
        "safety_bits": {flag.name: int(flag) for flag in SafetyFlag if flag.name != "NONE"},
        "discrete_actions": table,
        "cases": [scenario().record() for scenario in pendulum_scenarios()],
    }


class QuadrupedScript:
    """Runs a scenario on the Python quadruped MCU and records it as vector steps."""

    def __init__(self, name: str, **config: Any) -> None:
        self.name = name
        self.config = QuadrupedMcuConfig(**config)
        self.mcu = QuadrupedMcu(self.config)
        self.steps: list[Json] = []

    def action(self, t: int, values: list[float]) -> tuple[float, ...]:
        step: Json = {"op": "action", "t": t, "values": values}
        try:
            step["set_points"] = list(self.mcu.on_action(values, t))
            step["rejected"] = False
        except ValueError:
            step["set_points"] = list(self.mcu.set_points)
            step["rejected"] = True
        self.steps.append(step)
        return tuple(step["set_points"])

    def tick(
        self,
        t: int,
        counts: list[int],
        yaw: float = 0.0,
        pitch: float = 0.0,
        roll: float = 0.0,
        x: float = 0.0,
        y: float = 0.0,
        battery_v: float = 7.4,
    ) -> Any:
        out = self.mcu.tick(t, counts, yaw, pitch, roll, x, y, battery_v)
        self.steps.append(
            {
                "op": "tick",
                "t": t,
                "servo_counts": counts,
                "yaw": yaw,
                "pitch": pitch,
                "roll": roll,
                "x": x,
                "y": y,
                "battery_v": battery_v,
                "observation": list(out.observation),
                "set_points": list(out.set_points_rad),
                "limp": out.limp,
                "safety": int(out.safety),
            }
        )
        return out

    def stop(self) -> tuple[float, ...]:
        set_points = self.mcu.stop_servos()
        self.steps.append({"op": "stop", "set_points": list(set_points)})
        return set_points

    def release(self, t: int) -> None:
        self.mcu.release_servos(t)
        self.steps.append({"op": "release", "t": t})

    def record(self) -> Json:
        config = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.config).items()}
        return {"name": self.name, "config": config, "steps": self.steps}


MID8 = [2048] * 8
HOME = QuadrupedMcuConfig().servo_home_rad


def quadruped_scenarios() -> list[Callable[[], QuadrupedScript]]:
    def filter_and_map() -> QuadrupedScript:
        s = QuadrupedScript("filter_and_map")
        points = s.action(0, [0.5, -0.5, 0.25, 0.0, 1.0, -1.0, 0.1, -0.1])
        assert points[0] == HOME[0] + 0.8 * 0.25
        s.action(50_000, [0.5, -0.5, 0.25, 0.0, 1.0, -1.0, 0.1, -0.1])
        assert s.tick(60_000, MID8).safety == F.NONE
        return s

    def joint_limit() -> QuadrupedScript:
        s = QuadrupedScript("joint_limit", filter_alpha=1.0)
        points = s.action(0, [1.0] * 8)
        assert points[1] == -0.3 and points[0] == 1.3  # knee clamped at its straight stop
        assert s.tick(10_000, MID8).safety == F.JOINT_LIMIT
        assert s.tick(20_000, MID8).safety == F.NONE  # reported once
        s.action(30_000, [-1.0] * 8)
        s.action(40_000, [1.5, -7.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # clipped to [-1, 1]
        s.tick(50_000, MID8)
        return s

    def tilt_safe_pose() -> QuadrupedScript:
        s = QuadrupedScript("tilt_safe_pose", filter_alpha=1.0)
        s.action(0, [0.6] * 8)
        s.tick(10_000, MID8, pitch=math.pi / 4)  # at the limit: not tilted
        out = s.tick(20_000, MID8, pitch=0.8)
        assert out.safety & F.TILT and out.set_points_rad == HOME
        assert s.action(30_000, [1.0] * 8) == HOME  # the safety loop wins
        assert s.tick(40_000, MID8, roll=-0.9).safety & F.TILT
        assert s.tick(50_000, MID8, roll=0.1).safety == F.NONE
        assert s.action(60_000, [0.25] * 8)[0] == HOME[0] + 0.8 * 0.25
        return s

    def low_battery_limp() -> QuadrupedScript:
        s = QuadrupedScript("low_battery_limp")
        s.action(0, [0.4] * 8)
        counts = [1000, 3000, 2048, 2100, 1900, 2500, 2048, 1500]
        out = s.tick(10_000, counts, battery_v=6.3)
        assert out.limp and out.safety & F.LOW_BATTERY
        assert s.action(20_000, [1.0] * 8) == out.set_points_rad
        assert s.tick(30_000, counts, battery_v=6.5).limp  # hysteresis: 6.6 to clear
        assert s.tick(40_000, counts, battery_v=6.5, pitch=1.2).limp  # limp beats tilt
        assert not s.tick(50_000, counts, battery_v=6.7).limp
        return s

    def watchdog_holds() -> QuadrupedScript:
        s = QuadrupedScript("watchdog_holds", watchdog_timeout_us=100_000)
        s.tick(0, MID8)
        s.action(1_000, [0.8] * 8)
        assert s.tick(101_000, MID8).safety == F.NONE
        out = s.tick(101_001, [1500] * 8)
        assert out.safety == F.WATCHDOG and out.set_points_rad[0] != s.steps[1]["set_points"][0]
        assert s.tick(150_000, [1600] * 8).safety == F.WATCHDOG
        s.action(160_000, [0.0] * 8)
        assert s.tick(170_000, MID8).safety == F.NONE
        return s

    def stop_release_rezero() -> QuadrupedScript:
        s = QuadrupedScript("stop_release_rezero", watchdog_timeout_us=100_000)
        s.action(0, [0.5] * 8)
        s.tick(10_000, MID8, yaw=0.3, x=0.1)
        assert s.stop() == HOME
        assert s.action(20_000, [1.0] * 8) == HOME
        for k in range(1, 4):
            assert s.tick(k * 500_000, MID8, yaw=0.5, x=0.2).safety == F.SERVO_STOP
        s.release(2_000_000)
        out = s.tick(2_050_000, MID8, yaw=1.0, x=0.3)
        assert out.observation[8] == 0.0 and out.observation[11] == 0.0
        assert out.observation[12] == 0.0
        s.tick(2_100_000, MID8, yaw=1.2, x=0.32, y=0.05)
        return s

    def yaw_wraps() -> QuadrupedScript:
        s = QuadrupedScript("yaw_wraps")
        s.tick(0, MID8, yaw=3.0)
        out = s.tick(50_000, MID8, yaw=-3.0, x=0.01)
        assert 0.0 < out.observation[11] < 0.3  # turned left across ±π
        s.tick(100_000, MID8, yaw=-2.5, x=0.02, y=0.01)
        s.tick(150_000, MID8, yaw=2.9, x=0.015, y=-0.01)
        return s

    def non_finite_action() -> QuadrupedScript:
        s = QuadrupedScript("non_finite_action", watchdog_timeout_us=100_000)
        s.action(0, [0.2] * 8)
        s.action(50_000, [0.0] * 7 + [math.nan])
        s.action(60_000, [math.inf] + [0.0] * 7)
        assert s.steps[-1]["rejected"] and s.steps[-2]["rejected"]
        assert s.tick(100_001, MID8).safety == F.WATCHDOG  # refused actions do not feed it
        return s

    def random_walk() -> QuadrupedScript:
        s = QuadrupedScript("random_walk", filter_alpha=0.4, watchdog_timeout_us=120_000)
        rng = random.Random(8)
        t = 0
        counts = [2048] * 8
        yaw = x = y = 0.0
        for _ in range(300):
            t += rng.choice([0, 1, 20_000, 50_000, 50_000, 150_000])
            kind = rng.random()
            if kind < 0.4:
                s.action(t, [rng.uniform(-1.2, 1.2) for _ in range(8)])
            elif kind < 0.43:
                s.stop()
            elif kind < 0.46:
                s.release(t)
            else:
                counts = [min(4095, max(0, c + rng.randrange(-300, 301))) for c in counts]
                yaw = wrap_angle_py(yaw + rng.uniform(-0.4, 0.4))
                x += rng.uniform(-0.01, 0.03)
                y += rng.uniform(-0.01, 0.01)
                pitch = rng.choice([0.0, 0.1, -0.2, 0.9])
                roll = rng.choice([0.0, 0.05, -1.0])
                battery = rng.choice([7.4, 7.4, 7.0, 6.5, 6.3])
                s.tick(t, counts, yaw, pitch, roll, x, y, battery)
        seen = {step["safety"] for step in s.steps if step["op"] == "tick"}
        for flag in (F.TILT, F.LOW_BATTERY, F.WATCHDOG, F.SERVO_STOP, F.JOINT_LIMIT):
            assert any(bits & flag for bits in seen), flag
        return s

    return [
        filter_and_map,
        joint_limit,
        tilt_safe_pose,
        low_battery_limp,
        watchdog_holds,
        stop_release_rezero,
        yaw_wraps,
        non_finite_action,
        random_walk,
    ]


def wrap_angle_py(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def quadruped_vectors() -> Json:
    default = QuadrupedScript("default").record()["config"]
    return {
        "tolerance": TOLERANCE,
        "default_config": default,
        "cases": [scenario().record() for scenario in quadruped_scenarios()],
    }


def render(data: Json) -> str:
    # NaN and ±Infinity are written as JSON's common extension; both readers accept them.
    return json.dumps(data, indent=1, allow_nan=True) + "\n"


GENERATORS: dict[str, Callable[[], Json]] = {
    "filter.json": filter_vectors,
    "encoder.json": encoder_vectors,
    "watchdog.json": watchdog_vectors,
    "scheduler.json": scheduler_vectors,
    "pendulum.json": pendulum_vectors,
    "quadruped.json": quadruped_vectors,
    "codec.json": codec_vectors,
    "calibration.json": calibration_vectors,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report files that differ")
    args = parser.parse_args()
    stale = []
    for name, generate in GENERATORS.items():
        text = render({"generated_by": "firmware/tools/make_vectors.py", **generate()})
        path = VECTORS / name
        if path.exists() and path.read_text() == text:
            continue
        stale.append(name)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    for name in stale:
        print(f"{'stale' if args.check else 'wrote'}: tests/vectors/{name}")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
