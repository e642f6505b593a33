"""The self-test ``robotkit check`` runs: sensors, servos, the safety loop, the link.

Each check is a small function returning a :class:`CheckItem` (passed, failed or skipped,
with its figures); :func:`run_check` runs them in order and :class:`CheckReport` prints
them with the round trip's text histogram. The limits are named constants below, each with
where it comes from.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robotkit.bringup.calibrate import CalibratingDevice, hold, periods, read_record, write_checked
from robotkit.mcu.core import SafetyFlag
from robotkit.robots.base import RobotSpec
from robotkit.robots.pendulum import ARM_RANGE_RAD, ENCODER_COUNTS, SPIN_LIMIT_REV_S
from robotkit.robots.quadruped import SERVO_ACTION_RANGE_RAD, SERVO_NAMES

PINGS = 50
"""Round trips measured for the latency histogram."""
STEP_COMMAND = 0.2
"""The servo step, in action units (pendulum 0.31 rad, quadruped 0.16 rad)."""
STEP_RECORD_S = 1.0
"""How long a step's response is recorded."""
STEP_RISE_LIMIT_S = 0.45
"""A healthy servo passes 90 % of the step within this: the MCU's filter (α = 0.5 per
period) takes 3-4 periods, an HS-488HB-class servo turns 0.31 rad in under 0.1 s."""
STEP_ERROR_LIMIT_RAD = 0.02
"""Largest steady error after the step. On the default twin a healthy arm servo rests
0.004-0.016 rad from it (150 resets), one at 60 % strength 0.015-0.032 and one at half
strength 0.025-0.039: the pendulum's reaction against a soft (2 N·m/rad) servo."""
STEP_SETTLE_S = 2.0
"""Held before the step: a reset leaves the pendulum swinging, and its reaction moves the
arm for about 1.5 s. After a 1 s hold a healthy servo's error reached 0.021 rad, over the
limit, in 1 check of 30 (CI, 22 December)."""
STEP_BASELINE_S = 1.0
"""The arm's position before the step is the mean over the last this of the hold."""
ARM_NOISE_LIMIT_COUNTS = 10.0
"""Held arm: ADC noise above 10 counts (0.4°) is a loose wire or a noisy supply."""
ENCODER_NOISE_LIMIT_COUNTS = 4.0
"""The encoder's noise bound (second differences of a swinging pendulum) stays below this."""
FEEDBACK_NOISE_LIMIT_RAD = 0.01
"""Quadruped: a standing servo's feedback scatters less than this."""
IMU_NOISE_LIMIT_RAD = 0.02
"""Quadruped: pitch and roll scatter less than this standing."""
OBSERVATION_MARGIN = 0.1
"""Readings may exceed an observation field's range by this fraction of it, no more."""
TILT_PROBE_RAD = 1.0
"""The tilt trip is probed by adding this to the IMU's pitch offset for a moment (57°,
beyond the 45° limit): the board's own safety loop sees a fallen robot."""
SPIN_PROBE_COUNTS = 300.0
"""The spin trip is probed by turning the record's encoder offset by this many counts (of
1024) for a moment. The firmware takes the offset off the raw count before it derives the
pendulum's speed, so the next tick sees a 300-count jump: 4.9 rev/s over a 60 ms lockstep
period, 11.7 rev/s over a 25 ms stream tick, beyond the 2 rev/s limit with the pendulum at
rest. Restoring the record jumps back, and trips once more."""
SPIN_PROBE_S = 0.3
"""How long the probe record stays in force."""
SPIN_PROBES = 3
"""Probes at most, while none shows a tick that reports the limit crossed. A board ticks on
its timer; a served twin on a busy host may tick late, and 300 counts over a tick longer
than 146 ms read under 2 rev/s, rightly without SPIN. With one probe, a check of a
real-time served twin failed 3 times in 3 on a loaded host (issue #30)."""
SPIN_SETTLE_S = 0.3
"""After the restore: its own jump back trips SPIN once; then it must stay clear."""
HOLD_TOLERANCE = 2e-3
"""On the tick that raises SPIN the servo is held where the arm is: the reported set point
equals the reported arm angle (normalised, the same count) within float32 rounding."""
WATCHDOG_WAIT_S = 0.8
"""Silence longer than the 0.5 s watchdog timeout."""


@dataclass(frozen=True)
class CheckItem:
    name: str
    passed: bool | None
    """None: skipped (the figures say why)."""
    figures: str

    def line(self) -> str:
        mark = {True: "PASS", False: "FAIL", None: "SKIP"}[self.passed]
        return f"{mark}  {self.name:<22} {self.figures}"


@dataclass
class CheckReport:
    robot: str
    items: list[CheckItem] = field(default_factory=list)
    round_trips_ms: list[float] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(item.passed is None or bool(item.passed) for item in self.items)

    def text(self) -> str:
        lines = [f"robotkit check {self.robot}"]
        lines += [item.line() for item in self.items]
        lines += ["round trip (PING to ACK):", *latency_histogram(self.round_trips_ms)]
        lines.append("PASSED" if self.passed else "FAILED")
        return "\n".join(lines)


def latency_histogram(samples_ms: list[float], bins: int = 8, width: int = 40) -> list[str]:
    """A text histogram of ``samples_ms`` with p50/p95/max."""
    if not samples_ms:
        return ["  (no samples)"]
    values = np.asarray(samples_ms)
    counts, edges = np.histogram(values, bins=bins)
    top = max(1, int(counts.max()))
    lines = [
        f"  {lo:7.2f}-{hi:7.2f} ms |{'#' * round(width * c / top):<{width}}| {c}"
        for lo, hi, c in zip(edges[:-1], edges[1:], counts, strict=True)
    ]
    p50, p95 = np.percentile(values, [50, 95])
    lines.append(f"  p50 {p50:.2f} ms, p95 {p95:.2f} ms, max {values.max():.2f} ms")
    return lines


# -- the checks --------------------------------------------------------------------------
def check_latency(device: Any, spec: RobotSpec, report: CheckReport) -> CheckItem:
    report.round_trips_ms = [device.ping() * 1e3 for _ in range(PINGS)]
    p95 = float(np.percentile(report.round_trips_ms, 95))
    limit = spec.control_period_s * 1e3
    return CheckItem("round-trip latency", p95 < limit, f"p95 {p95:.2f} ms (limit {limit:g} ms)")


def check_sensors(observations: np.ndarray, spec: RobotSpec) -> list[CheckItem]:
    """Finite, within range, and quiet while held."""
    fields_ = spec.observation_fields
    low = np.array([f.low for f in fields_])
    high = np.array([f.high for f in fields_])
    margin = OBSERVATION_MARGIN * (high - low)
    outside = [
        f.name
        for i, f in enumerate(fields_)
        if not np.all(np.isfinite(observations[:, i]))
        or np.any(observations[:, i] < low[i] - margin[i])
        or np.any(observations[:, i] > high[i] + margin[i])
    ]
    sane = CheckItem(
        "sensors in range",
        not outside,
        "all fields" if not outside else "out of range: " + ", ".join(outside),
    )
    return [sane, *(_pendulum_noise if spec.name == "pendulum" else _quadruped_noise)(observations)]


def _pendulum_noise(observations: np.ndarray) -> list[CheckItem]:
    arm_counts = float(np.std(observations[:, 3]) * 4095 / math.pi)
    theta = np.unwrap(np.arctan2(observations[:, 1], observations[:, 0]))
    encoder = float(np.std(np.diff(theta, 2)) / math.sqrt(6) * 1024 / (2 * math.pi))
    return [
        CheckItem(
            "arm ADC noise",
            arm_counts < ARM_NOISE_LIMIT_COUNTS,
            f"{arm_counts:.2f} counts (limit {ARM_NOISE_LIMIT_COUNTS:g})",
        ),
        CheckItem(
            "encoder noise",
            encoder < ENCODER_NOISE_LIMIT_COUNTS,
            f"<= {encoder:.2f} counts (limit {ENCODER_NOISE_LIMIT_COUNTS:g})",
        ),
    ]


def _quadruped_noise(observations: np.ndarray) -> list[CheckItem]:
    feedback = float(np.max(np.std(observations[:, :8], axis=0)))
    imu = float(np.max(np.std(observations[:, 9:11], axis=0)))
    return [
        CheckItem(
            "servo feedback noise",
            feedback < FEEDBACK_NOISE_LIMIT_RAD,
            f"worst {feedback:.4f} rad (limit {FEEDBACK_NOISE_LIMIT_RAD:g})",
        ),
        CheckItem(
            "IMU noise",
            imu < IMU_NOISE_LIMIT_RAD,
            f"worst {imu:.4f} rad (limit {IMU_NOISE_LIMIT_RAD:g})",
        ),
    ]


@dataclass(frozen=True)
class StepResponse:
    rise_s: float
    """Time to 90 % of the step (inf: never)."""
    error_rad: float
    """|final − target| over the last third of the record."""

    @property
    def passed(self) -> bool:
        return bool(self.rise_s <= STEP_RISE_LIMIT_S and self.error_rad <= STEP_ERROR_LIMIT_RAD)

    def figures(self) -> str:
        return f"90 % in {self.rise_s:.2f} s, error {self.error_rad:.3f} rad"


def step_response(
    device: CalibratingDevice, spec: RobotSpec, index: int, start: np.ndarray
) -> StepResponse:
    """Rest at ``start``, step servo ``index`` by STEP_COMMAND, record its feedback."""
    period = spec.control_period_s
    channel = 3 if spec.name == "pendulum" else index
    span = ARM_RANGE_RAD if spec.name == "pendulum" else SERVO_ACTION_RANGE_RAD[index]
    settled = hold(device, start, periods(STEP_SETTLE_S, period))
    before = settled[-periods(STEP_BASELINE_S, period) :, channel].mean()
    target = start.copy()
    target[index] += STEP_COMMAND
    trace = hold(device, target, periods(STEP_RECORD_S, period))[:, channel]
    goal = before + STEP_COMMAND * span
    reached = np.nonzero((trace - before) >= 0.9 * (goal - before))[0]
    rise = (reached[0] + 1) * period if reached.size else math.inf
    error = float(abs(trace[-len(trace) // 3 :].mean() - goal))
    hold(device, start, periods(0.5, period))
    return StepResponse(rise, error)


def check_servos(device: CalibratingDevice, spec: RobotSpec, rest: np.ndarray) -> list[CheckItem]:
    names = ("arm servo",) if spec.name == "pendulum" else SERVO_NAMES
    items = []
    for index, name in enumerate(names):
        response = step_response(device, spec, index, rest)
        items.append(CheckItem(f"step {name}", response.passed, response.figures()))
    return items


def _raised(device: CalibratingDevice, action: np.ndarray, count: int) -> SafetyFlag:
    bits = SafetyFlag.NONE
    for _ in range(count):
        bits |= device.step(action).safety
    return bits


def check_end_stop(device: CalibratingDevice, spec: RobotSpec) -> CheckItem:
    """Pendulum: a full-scale command must raise ARM_LIMIT and stop at the soft limit."""
    period = spec.control_period_s
    full = np.ones(1, np.float32)
    bits = _raised(device, full, periods(1.0, period))
    arm = float(device.step(full).observation[3])
    hold(device, np.zeros(1, np.float32), periods(1.0, period))
    tripped = bool(bits & SafetyFlag.ARM_LIMIT)
    inside = arm < ARM_RANGE_RAD * 0.95
    return CheckItem("end stop", tripped and inside, f"ARM_LIMIT {tripped}, arm {arm:.3f} rad")


@dataclass(frozen=True)
class SpinProbe:
    """What :func:`check_spin` saw. It judges the board by what the board reports: the
    speed it derived on each tick and whether that tick carried SPIN (the safety loop trips
    on exactly that speed), not by whether a timing window caught the trip."""

    before: bool
    """SPIN raised before the probe (the pendulum itself spinning: nothing to learn)."""
    probes: int
    """Probes run (another follows one in which no tick reported the limit crossed)."""
    fastest_rev_s: float
    """The largest speed any tick of the last probe reported (signed; nan: none seen)."""
    ignored_rev_s: float
    """A speed at or past the limit that a tick reported without SPIN (nan: none)."""
    apparent_rev_s: float
    """The pendulum's speed reported on the tick that raised SPIN (nan: none did)."""
    hold_gap: float
    """|set point − arm / range| on that tick (normalised; 0 when the servo holds)."""
    cleared: bool
    """No tick under the limit carried SPIN over the second SPIN_SETTLE_S of the rest after
    the restore."""

    @property
    def crossed(self) -> bool:
        """Some tick reported a speed at or past the limit."""
        return abs(self.fastest_rev_s) >= SPIN_LIMIT_REV_S

    @property
    def passed(self) -> bool:
        held = self.hold_gap <= HOLD_TOLERANCE
        ignored = not math.isnan(self.ignored_rev_s)
        return not self.before and self.crossed and not ignored and held and self.cleared

    def figures(self) -> str:
        if self.before:
            return "SPIN raised before the probe: let the pendulum hang still"
        jump = f"a {SPIN_PROBE_COUNTS:g}-count encoder jump"
        if not math.isnan(self.ignored_rev_s):
            return (
                f"SPIN False at {self.ignored_rev_s:+.1f} rev/s reported on {jump} "
                f"(limit {SPIN_LIMIT_REV_S:g} rev/s)"
            )
        if not self.crossed:
            return (
                f"no tick reported {SPIN_LIMIT_REV_S:g} rev/s on {jump} in {self.probes} "
                f"probes (fastest {self.fastest_rev_s:+.1f} rev/s): the board saw the jump "
                "over too long a tick (a late tick: a busy host?) or misses it"
            )
        held = "held" if self.hold_gap <= HOLD_TOLERANCE else "NOT held"
        tries = f", probe {self.probes} of {SPIN_PROBES}" if self.probes > 1 else ""
        return (
            f"SPIN True at {self.apparent_rev_s:+.1f} rev/s (apparent), servo {held} "
            f"(gap {self.hold_gap:.4f}), cleared after {self.cleared}{tries}"
        )


def _spin_probe(
    device: CalibratingDevice, original: Any, step: np.ndarray, count: int
) -> list[Any]:
    """Every reading while the record's encoder offset is shifted by SPIN_PROBE_COUNTS (a
    RemoteDevice's whole stream: in real time SPIN lasts one stream tick, maybe between two
    steps); the record is restored afterwards."""
    shifted = (original.values["encoder_offset_counts"] + SPIN_PROBE_COUNTS) % ENCODER_COUNTS
    streamed: list[Any] = []
    watching = hasattr(device, "observed")  # a RemoteDevice: every observation it receives
    try:
        if watching:
            device.observed = streamed  # type: ignore[attr-defined]
        write_checked(device, original.replace(encoder_offset_counts=shifted))
        probe = [device.step(step) for _ in range(count)]
    finally:
        if watching:
            device.observed = None  # type: ignore[attr-defined]
        write_checked(device, original)
    return streamed or probe


def check_spin(device: CalibratingDevice, spec: RobotSpec) -> CheckItem:
    """Pendulum: a tick that reports a speed at or beyond the spin limit must raise SPIN and
    halt the servo, and SPIN must clear once the speed is back below. Probed through the
    encoder offset (SPIN_PROBE_COUNTS), restored afterwards; the servo is mid-step when the
    probe lands, so a servo that keeps following shows a gap between its set point and the
    arm. A probe in which no tick reported the limit crossed proves nothing either way (a
    served twin on a loaded host may tick late and see the jump over a long tick), so
    another follows, up to SPIN_PROBES."""
    period = spec.control_period_s
    rest = np.zeros(1, np.float32)
    step = np.array([STEP_COMMAND], np.float32)
    before = _raised(device, rest, periods(0.3, period)) | device.step(step).safety
    if before & SafetyFlag.SPIN:
        result = SpinProbe(True, 0, math.nan, math.nan, math.nan, math.inf, False)
        return CheckItem("spin limit", False, result.figures())
    original = read_record(device, "pendulum")
    probes = 0
    while True:
        probes += 1
        readings = _spin_probe(device, original, step, periods(SPIN_PROBE_S, period))
        speeds = [float(np.asarray(r.observation)[2]) for r in readings]
        if probes == SPIN_PROBES or any(abs(v) >= SPIN_LIMIT_REV_S for v in speeds):
            break
        hold(device, rest, periods(SPIN_SETTLE_S, period))  # the restore's jump, if seen
    fastest = max(speeds, key=abs, default=math.nan)
    fast = [
        (reading, speed)
        for reading, speed in zip(readings, speeds, strict=True)
        if abs(speed) >= SPIN_LIMIT_REV_S
    ]
    ignored = next((v for r, v in fast if not r.safety & SafetyFlag.SPIN), math.nan)
    trip = next((r for r, _ in fast if r.safety & SafetyFlag.SPIN), None)
    hold(device, rest, periods(SPIN_SETTLE_S, period))
    settled = [device.step(rest) for _ in range(periods(SPIN_SETTLE_S, period))]
    cleared = not any(
        r.safety & SafetyFlag.SPIN and abs(float(np.asarray(r.observation)[2])) < SPIN_LIMIT_REV_S
        for r in settled
    )
    rev_s, gap = math.nan, math.inf
    if trip is not None:
        observation = np.asarray(trip.observation, np.float64)
        rev_s = float(observation[2])
        gap = float(abs(observation[5] - observation[3] / ARM_RANGE_RAD))
    result = SpinProbe(False, probes, fastest, ignored, rev_s, gap, cleared)
    return CheckItem("spin limit", result.passed, result.figures())


def check_tilt(device: CalibratingDevice, spec: RobotSpec) -> CheckItem:
    """Quadruped: a reading beyond the tilt limit must raise TILT (probed through the
    IMU offset, restored afterwards)."""
    original = read_record(device, "quadruped")
    probe = original.replace(
        imu_pitch_offset_rad=original.values["imu_pitch_offset_rad"] + TILT_PROBE_RAD
    )
    try:
        write_checked(device, probe)
        bits = _raised(device, np.zeros(8, np.float32), periods(0.3, spec.control_period_s))
    finally:
        write_checked(device, original)
    cleared = _raised(device, np.zeros(8, np.float32), periods(0.5, spec.control_period_s))
    ok = bool(bits & SafetyFlag.TILT) and not cleared & SafetyFlag.TILT
    return CheckItem("tilt trip", ok, f"TILT {bool(bits & SafetyFlag.TILT)}, cleared after")


def check_watchdog(device: Any, spec: RobotSpec) -> CheckItem:
    """Stay silent past the watchdog timeout; the streamed observations must say WATCHDOG.
    A lockstep device streams nothing between actions: skipped."""
    time.sleep(WATCHDOG_WAIT_S)
    seen = SafetyFlag.NONE
    streamed = 0
    deadline = time.perf_counter() + 0.3
    while (remaining := deadline - time.perf_counter()) > 0:
        data = device.transport.receive(remaining)
        packet = device.codec.decode(data) if data is not None else None
        if packet is not None and packet.header.message_id.name == "OBSERVATION":
            streamed += 1
            seen |= SafetyFlag(packet.header.safety & 0x7F)
    if not streamed:
        return CheckItem("watchdog", None, "the device streams nothing between actions")
    tripped = bool(seen & SafetyFlag.WATCHDOG)
    return CheckItem("watchdog", tripped, f"WATCHDOG {tripped} after {WATCHDOG_WAIT_S:g} s silent")


def run_check(device: Any, spec: RobotSpec, seed: int | None = None) -> CheckReport:
    """The whole self-test on a board (``RemoteDevice``); about 20 s on a real-time one."""
    report = CheckReport(spec.name)
    report.items.append(check_latency(device, spec, report))
    first = device.reset(seed=seed)
    rest = (
        np.array([first.observation[5]], np.float32)
        if spec.name == "pendulum"
        else np.zeros(8, np.float32)
    )
    report.items += check_sensors(hold(device, rest, periods(1.5, spec.control_period_s)), spec)
    if spec.name == "pendulum":
        rest = np.zeros(1, np.float32)
    report.items += check_servos(device, spec, rest)
    if spec.name == "pendulum":
        report.items.append(check_end_stop(device, spec))
        report.items.append(check_spin(device, spec))
    else:
        report.items.append(check_tilt(device, spec))
    report.items.append(check_watchdog(device, spec))
    return report
