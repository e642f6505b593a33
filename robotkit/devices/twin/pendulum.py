"""The pendulum twin: MuJoCo plant + the virtual pendulum MCU, stepped in lockstep."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import mujoco
import numpy as np

from robotkit.calibration import CalibrationRecord
from robotkit.devices.base import Action, Reading
from robotkit.devices.twin.base import TwinBase
from robotkit.devices.twin.realism import TwinRealism
from robotkit.mcu.pendulum import PendulumMcu, PendulumMcuConfig
from robotkit.paths import scene_path
from robotkit.robots.base import RobotSpec
from robotkit.robots.pendulum import ARM_RANGE_RAD, ENCODER_COUNTS, PENDULUM

SERVO_STOP_S = 2.0
"""Between episodes the servo stops for this long, leaving the pendulum swinging."""

_TWO_PI = 2.0 * math.pi
_ADC_FULL = 4095.0
"""The record's arm ADC figures are in counts of the board's 12-bit ADC."""


@dataclass(frozen=True)
class PendulumUnit:
    """One unit's mounting errors and the record that corrects them, as the board's glue
    code sees them (``TwinRealism``'s calibration-error fields and the calibration record).

    The encoder reads ``encoder_offset`` more than the pendulum's angle; the firmware
    subtracts the record's ``encoder_offset_counts`` (rounded to a whole count) from the raw
    count before the MCU derives the pendulum's speed from it (``mcu_encoder``). The
    record's offset is in counts of the board's 1024-count encoder (``calibrate`` writes it
    so, ``check`` turns it by 300 of them), as its arm figures are in 12-bit ADC counts; a
    twin with a finer encoder (``twin://ideal``: 2**24 counts) applies it scaled to its own
    ``encoder_counts``, as it scales the arm figures to its own ADC.
    The feedback potentiometer reads ``counts = 2047.5 + adc_offset + adc_gain·4095/π·arm``
    (12-bit counts); the firmware turns a count into the arm angle with the record,
    ``(counts − arm_center_counts) / arm_counts_per_rad``. A servo command ``u`` (the MCU's
    set point) becomes the pulse ``servo_direction·u + servo_trim``; the arm then turns to
    ``direction·pulse·π/2 + servo_offset``. With no errors and the default record everything
    here is skipped, so the twin behaves exactly as one without it.
    """

    encoder_offset_rad: float = 0.0
    adc_offset_counts: float = 0.0
    adc_gain: float = 1.0
    servo_offset_rad: float = 0.0
    servo_sign: float = 1.0
    record: CalibrationRecord | None = None
    encoder_counts: int = ENCODER_COUNTS
    """Counts per revolution of the twin's encoder (``TwinRealism.encoder_counts``)."""

    @cached_property
    def encoder_shift(self) -> int:
        """The record's encoder offset as the firmware applies it, in the twin's encoder
        counts: ``std::lround`` to whole counts (0 without a record). The record counts the
        board's 1024 a revolution; on a 1024-count twin the scale is exactly 1, so the shift
        is the firmware's bit for bit."""
        if self.record is None:
            return 0
        offset = self.record.values["encoder_offset_counts"] * self.encoder_counts
        offset /= ENCODER_COUNTS
        return int(math.copysign(math.floor(abs(offset) + 0.5), offset))

    def mcu_encoder(self, raw: int) -> int:
        """The count the firmware hands the MCU: the raw count less the record's offset,
        in [0, encoder_counts) (``PendulumCalibration::encoder``)."""
        shift = self.encoder_shift
        return (raw - shift) % self.encoder_counts if shift else raw

    @cached_property
    def corrects_arm(self) -> bool:
        """The record's arm figures differ from the defaults (the glue converts counts)."""
        if self.record is None:
            return False
        default = CalibrationRecord.default("pendulum").values
        return any(
            self.record.values[name] != default[name]
            for name in ("arm_center_counts", "arm_counts_per_rad")
        )

    @property
    def adc_error(self) -> bool:
        return self.adc_offset_counts != 0.0 or self.adc_gain != 1.0

    @cached_property
    def servo_changes(self) -> bool:
        record = self.record.values if self.record else {}
        trimmed = record.get("servo_trim", 0.0) != 0.0 or record.get("servo_direction", 1.0) != 1.0
        return trimmed or self.servo_offset_rad != 0.0 or self.servo_sign != 1.0

    def servo_target(self, command: float) -> float:
        """Arm set point in rad for the MCU's servo command."""
        record = self.record.values if self.record else {}
        pulse = record.get("servo_direction", 1.0) * command + record.get("servo_trim", 0.0)
        return self.servo_sign * pulse * ARM_RANGE_RAD + self.servo_offset_rad

    def raw_counts(self, nominal: float, full: int) -> float:
        """The potentiometer's reading (in the twin's ``full``-count ADC) for the count
        ``nominal`` an exact one would give."""
        scale = full / _ADC_FULL
        centre = full / 2.0
        return centre + self.adc_offset_counts * scale + self.adc_gain * (nominal - centre)

    def mcu_counts(self, raw: float, full: int) -> float:
        """The count the firmware hands the MCU: the raw reading through the record's
        conversion, re-expressed on the MCU's nominal scale."""
        if self.record is None:
            return raw
        scale = full / _ADC_FULL
        angle = (raw - self.record.values["arm_center_counts"] * scale) / (
            self.record.values["arm_counts_per_rad"] * scale
        )
        return (angle / ARM_RANGE_RAD + 1.0) / 2.0 * full


class NoiseSource:
    """Standard normal and uniform draws from one seeded generator, taken in blocks.

    Drawing one scalar at a time from numpy costs microseconds per call; a block per few
    hundred steps keeps the twin's own code small beside the physics.
    """

    def __init__(self, rng: np.random.Generator, block: int = 1024) -> None:
        self._rng = rng
        self._block = block
        self._normal = rng.standard_normal(block)
        self._uniform = rng.random(block)
        self._next_normal = 0
        self._next_uniform = 0

    def normal(self) -> float:
        if self._next_normal == self._block:
            self._normal, self._next_normal = self._rng.standard_normal(self._block), 0
        value = float(self._normal[self._next_normal])
        self._next_normal += 1
        return value

    def uniform(self, low: float, high: float) -> float:
        if self._next_uniform == self._block:
            self._uniform, self._next_uniform = self._rng.random(self._block), 0
        value = float(self._uniform[self._next_uniform])
        self._next_uniform += 1
        return low + (high - low) * value


class PendulumGeometry:
    """The pendulum's body for a drawn dowel length and tip mass (factors of the model's):
    the dowel's end and the tip move out, the dowel's mass scales with its length, and the
    body's mass, centre of mass and inertia come from MuJoCo's compiler, as the model's
    own do. Copied into a live model, whose derived constants ``mj_setConst`` then
    refreshes."""

    def __init__(self) -> None:
        self._spec = mujoco.MjSpec.from_file(str(scene_path("pendulum")))
        self._dowel = self._spec.geom("dowel")
        self._tip = self._spec.geom("tip")
        self._fromto = np.array(self._dowel.fromto, dtype=np.float64)
        self._tip_pos = np.array(self._tip.pos, dtype=np.float64)
        self._dowel_mass = float(self._dowel.mass)
        self._tip_mass = float(self._tip.mass)
        self._scratch: mujoco.MjData | None = None

    def __deepcopy__(self, memo: dict[int, Any]) -> PendulumGeometry:
        """A copy that shares the spec: MuJoCo cannot copy an ``MjSpec``, and every
        :meth:`apply` writes all four fields it reads before it compiles, so no copy sees
        another's geometry. (The clairvoyant planner copies the twin, geometry and all.)"""
        clone = copy.copy(self)
        clone._scratch = None
        memo[id(self)] = clone
        return clone

    def apply(self, model: mujoco.MjModel, length: float, tip_mass: float) -> None:
        self._dowel.fromto = self._fromto * length  # the dowel starts at the joint
        self._dowel.mass = self._dowel_mass * length
        self._tip.pos = self._tip_pos * length
        self._tip.mass = self._tip_mass * tip_mass
        compiled = self._spec.compile()
        body = model.body("pendulum").id
        for name in ("body_mass", "body_ipos", "body_inertia", "body_iquat"):
            getattr(model, name)[body] = getattr(compiled, name)[compiled.body("pendulum").id]
        for geom in ("dowel", "tip"):
            mine, theirs = model.geom(geom).id, compiled.geom(geom).id
            for name in ("geom_pos", "geom_size", "geom_rbound", "geom_aabb"):
                getattr(model, name)[mine] = getattr(compiled, name)[theirs]
        if self._scratch is None:
            self._scratch = mujoco.MjData(model)
        mujoco.mj_setConst(model, self._scratch)


class PendulumTwin(TwinBase):
    """Behaves as a pendulum board does, with the MuJoCo plant in place of the hardware.

    One :meth:`step` is one control period: the action reaches the MCU after the (jittered)
    latency, the MCU filters it and moves the servo, and the period ends with a stream tick
    whose reading the MCU derives from quantised, noisy sensors over measured time.
    """

    spec: RobotSpec = PENDULUM

    def __init__(
        self,
        discrete: bool = False,
        realism: TwinRealism | None = None,
        mcu_config: PendulumMcuConfig | None = None,
    ) -> None:
        super().__init__("pendulum", realism)
        self.discrete = discrete
        base = mcu_config or PendulumMcuConfig()
        self.mcu_config = replace(
            base, encoder_counts=self.realism.encoder_counts, arm_counts=self.realism.arm_counts
        )
        self.mcu = PendulumMcu(self.mcu_config)
        self._arm_q = self.plant.joint_qpos_address("arm")
        self._pendulum_q = self.plant.joint_qpos_address("pendulum")
        self._pendulum_v = self.plant.joint_dof_address("pendulum")
        self._arm_v = self.plant.joint_dof_address("arm")
        self._noise = NoiseSource(self._rng)
        self._sensed_arm: float | None = None
        self.supply_factor = 1.0
        self.unit = self._unit_errors(self.realism)
        self._weaken_servo(self.realism.servo_strength)
        self._scale_servos(np.zeros(1, dtype=int), self._servo_factors(self.realism))
        self.plant.model.dof_damping[self._pendulum_v] *= self.realism.pendulum_damping
        self._geometry: PendulumGeometry | None = None
        self._prepare_randomization(np.zeros(1, dtype=int), ())

    @staticmethod
    def _unit_errors(realism: TwinRealism) -> PendulumUnit:
        if realism.imu_pitch_bias_rad or realism.imu_roll_bias_rad:
            raise ValueError("the pendulum has no IMU: leave imu_*_bias_rad at 0")
        if len(realism.servo_offsets_rad) > 1 or any(i != 0 for i in realism.reversed_servos):
            raise ValueError("the pendulum has one servo (index 0)")
        return PendulumUnit(
            encoder_offset_rad=realism.encoder_offset_counts / ENCODER_COUNTS * _TWO_PI,
            adc_offset_counts=realism.arm_adc_offset_counts,
            adc_gain=realism.arm_adc_gain,
            servo_offset_rad=sum(realism.servo_offsets_rad),
            servo_sign=-1.0 if realism.reversed_servos else 1.0,
            encoder_counts=realism.encoder_counts,
        )

    @staticmethod
    def _servo_factors(realism: TwinRealism) -> dict[str, np.ndarray]:
        factors = {}
        for name in ("servo_stiffness", "servo_damping", "servo_torque"):
            values = getattr(realism, name) or (1.0,)
            if len(values) != 1:
                raise ValueError(f"the pendulum has one servo, got {name} {values}")
            factors[name] = np.asarray(values, dtype=np.float64)
        return factors

    def _weaken_servo(self, strength: tuple[float, ...]) -> None:
        """Scale the arm servo's stiffness, damping and torque limit (a worn servo)."""
        if not strength:
            return
        if len(strength) != 1:
            raise ValueError(f"the pendulum has one servo, got servo_strength {strength}")
        model = self.plant.model
        model.actuator_gainprm[0, 0] *= strength[0]
        model.actuator_biasprm[0, 1:3] *= strength[0]
        self._nominal_forcerange[0] *= strength[0]
        model.actuator_forcerange[0] = self._nominal_forcerange[0]

    def install_calibration(self, record: CalibrationRecord) -> None:
        """Apply the board's calibration record as its firmware does: the encoder offset
        comes off the raw count before the MCU derives the pendulum's speed (so a record
        changed between two ticks shows the MCU a jump, as on the board); the arm ADC's
        centre and scale, the servo's trim and direction."""
        if record.robot != "pendulum":
            raise ValueError(f"a {record.robot} calibration record on the pendulum twin")
        self.unit = replace(self.unit, record=record)

    def mount_encoder_offset(self, counts: float) -> None:
        """Turn the encoder's mounting so it reads ``counts`` (of the board's 1024) more,
        on top of ``TwinRealism.encoder_offset_counts`` (``sim-device --encoder-offset``)."""
        offset = self.unit.encoder_offset_rad + counts / ENCODER_COUNTS * _TWO_PI
        self.unit = replace(self.unit, encoder_offset_rad=offset)

    # -- physics getters (dm_control style: names, not indices) ---------------------------
    def arm_angle(self) -> float:
        return float(self.plant.data.qpos[self._arm_q])

    def pendulum_angle(self) -> float:
        """True pendulum angle from upright, wrapped to (-π, π]."""
        angle = math.fmod(float(self.plant.data.qpos[self._pendulum_q]), _TWO_PI)
        if angle > math.pi:
            angle -= _TWO_PI
        elif angle <= -math.pi:
            angle += _TWO_PI
        return angle

    def pendulum_velocity_rev_s(self) -> float:
        return float(self.plant.data.qvel[self._pendulum_v]) / _TWO_PI

    # -- sensors --------------------------------------------------------------------------
    def _read_encoder(self) -> int:
        counts = self.realism.encoder_counts
        exact = self.pendulum_angle() / _TWO_PI * counts
        if self.unit.encoder_offset_rad:
            exact += self.unit.encoder_offset_rad / _TWO_PI * counts
        if self.realism.encoder_noise_counts:
            exact += self._noise.normal() * self.realism.encoder_noise_counts
        return round(exact) % counts

    def _sensed_arm_angle(self) -> float:
        """The arm angle the potentiometer sees: the arm's, through the gears' play."""
        play = self.realism.arm_backlash_rad / 2
        arm = self.arm_angle()
        if play and self._sensed_arm is not None:
            self._sensed_arm = min(arm + play, max(arm - play, self._sensed_arm))
        else:
            self._sensed_arm = arm
        return self._sensed_arm

    def _read_arm(self) -> int:
        full = self.realism.arm_counts - 1
        exact = (self._sensed_arm_angle() / ARM_RANGE_RAD + 1.0) / 2.0 * full
        unit = self.unit
        if unit.adc_error:
            exact = unit.raw_counts(exact, full)
        if self.realism.arm_noise_counts:
            exact += self._noise.normal() * self.realism.arm_noise_counts
        if unit.corrects_arm:
            exact = unit.mcu_counts(min(full, max(0, round(exact))), full)
        return min(full, max(0, round(exact)))

    def _set_servo(self, command: float) -> None:
        unit = self.unit
        target = unit.servo_target(command) if unit.servo_changes else command * ARM_RANGE_RAD
        if abs(target - self.plant.data.ctrl[0]) < self.realism.servo_deadband_rad:
            return  # inside the servo's deadband: it holds the set point it has
        self.plant.data.ctrl[0] = target

    def _tick(self) -> Reading:
        encoder = self.unit.mcu_encoder(self._read_encoder())
        tick = self.mcu.tick(self.now_us(), encoder, self._read_arm())
        return self._reading(tick.observation, tick.safety)

    # -- device interface ------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Reading:
        """New episode. With a seed (or on the first reset) the plant starts afresh from a
        seeded random state; otherwise from where the last episode left it. Either way the
        servo then stops for 2 s of simulated time while the MCU keeps streaming."""
        if seed is not None or not self._started:
            self._rng = np.random.default_rng(seed)
            self._noise = NoiseSource(self._rng)
            self._randomise_state()
            self._started = True
        self._draw_episode(seed)
        self._draw_supply()
        self._set_servo(self.mcu.stop_servo(self._read_arm()))
        for _ in range(math.ceil(SERVO_STOP_S / PENDULUM.control_period_s - 1e-9) - 1):
            self._tick_after(self._substeps)
        self.mcu.release_servo(self.now_us())
        return self._tick_after(self._substeps)

    def _randomise_state(self) -> None:
        self.plant.reset_to_keyframe("home")
        data = self.plant.data
        data.qpos[self._arm_q] = self._rng.uniform(-0.5, 0.5)
        data.qpos[self._pendulum_q] = math.pi + self._rng.normal(0.0, 0.5)
        data.qvel[self._pendulum_v] = self._rng.normal(0.0, 2.0)
        data.ctrl[0] = data.qpos[self._arm_q]
        self._sensed_arm = None
        self.mcu = PendulumMcu(self.mcu_config)
        self._seq = 0
        self._ack_seq = -1

    def _apply_plant_draws(self, draws: dict[str, np.ndarray]) -> None:
        if "pendulum_damping" in draws:
            self.plant.model.dof_damping[self._pendulum_v] *= draws["pendulum_damping"][0]
        if "pendulum_length" in draws or "tip_mass" in draws:
            if self._geometry is None:
                self._geometry = PendulumGeometry()
            length = float(draws["pendulum_length"][0]) if "pendulum_length" in draws else 1.0
            tip = float(draws["tip_mass"][0]) if "tip_mass" in draws else 1.0
            self._geometry.apply(self.plant.model, length, tip)

    def _uniform(self, low: float, high: float) -> float:
        return self._noise.uniform(low, high)

    def _normal(self) -> float:
        return self._noise.normal()

    # -- actions ---------------------------------------------------------------------------
    def apply(self, action: Action) -> None:
        """Hand an action to the MCU now: it filters and limits it and the servo takes the
        new set point at once (what the board does when an action arrives)."""
        if self.discrete:
            command = self.mcu.on_discrete_action(int(action), self.now_us())
        else:
            command = self.mcu.on_action(float(np.asarray(action).reshape(-1)[0]), self.now_us())
        self._set_servo(command)
        self._ack_seq = self._seq
