"""The quadruped twin: MuJoCo plant + the virtual quadruped MCU, stepped in lockstep."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np

from robotkit.calibration import CalibrationRecord
from robotkit.devices.base import Action, Reading
from robotkit.devices.twin.base import TwinBase
from robotkit.devices.twin.realism import TwinRealism
from robotkit.mcu.quadruped import QuadrupedMcu, QuadrupedMcuConfig, QuadrupedTick
from robotkit.robots.base import RobotSpec
from robotkit.robots.quadruped import (
    BATTERY_NOMINAL_V,
    LEGS,
    QUADRUPED,
    SERVO_NAMES,
    TILT_LIMIT_RAD,
)

SERVO_STOP_S = 2.0
"""Between episodes the servos hold the standing pose for this long while the robot settles."""

FALLEN_HEIGHT_M = 0.06
"""A torso centre below this (standing: 0.135 m) counts as fallen when deciding whether a
reset must put the robot back on its feet."""

_ACTUATION = int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)

SERVO_GAIN_LIMITS = (0.5, 2.0)
"""The board keeps a record's servo gain within these (``kMinServoGain``, ``kMaxServoGain``
in firmware/lib/robotkit/src/robotkit/calibration.h)."""


class QuadrupedTwin(TwinBase):
    """Behaves as a quadruped board does, with the MuJoCo plant in place of the hardware.

    One :meth:`step` is one 50 ms control period: the action reaches the MCU after the
    (jittered) latency, the MCU filters, maps and clamps it and moves the 8 servos, and the
    period ends with a stream tick whose reading the MCU derives from quantised, noisy
    servo feedback, a noisy and drifting IMU, the torso's true position (the position
    source) and the battery voltage.

    A reset stands the robot up at the ``home`` keyframe when it has fallen, on the first
    reset and on every seeded one (a person puts the robot back on its feet); otherwise it
    stays where the last episode left it. Either way the servos then hold the standing pose
    for 2 s of simulated time while the MCU keeps streaming.
    """

    spec: RobotSpec = QUADRUPED
    discrete = False

    def __init__(
        self,
        realism: TwinRealism | None = None,
        mcu_config: QuadrupedMcuConfig | None = None,
        battery_voltage_v: float = BATTERY_NOMINAL_V,
        start_noise_rad: float = 0.05,
        camera: str = "track",
        discrete: bool = False,
    ) -> None:
        if discrete:
            raise ValueError("the quadruped has no discrete actions")
        super().__init__("quadruped", realism)
        unmodelled = {
            name: getattr(self.realism, name)
            for name in (
                "servo_deadband_rad",
                "arm_backlash_rad",
                "encoder_offset_counts",
                "arm_adc_offset_counts",
            )
            if getattr(self.realism, name)
        }
        for name in ("arm_adc_gain", "pendulum_damping"):
            if getattr(self.realism, name) != 1.0:
                unmodelled[name] = getattr(self.realism, name)
        if unmodelled:
            raise ValueError(
                f"the quadruped twin does not model {', '.join(unmodelled)}; leave them at "
                "their defaults"
            )
        base = mcu_config or QuadrupedMcuConfig()
        self.mcu_config = replace(base, feedback_counts=self.realism.arm_counts)
        self.mcu = QuadrupedMcu(self.mcu_config)
        self.battery_voltage_v = battery_voltage_v
        """Battery voltage the MCU reads; lower it below the cut-off to see the servos go limp."""
        self.start_noise_rad = start_noise_rad
        self.camera = camera
        model = self.plant.model
        self._servo_q = np.array([self.plant.joint_qpos_address(n) for n in SERVO_NAMES])
        self._actuators = np.array([model.actuator(n).id for n in SERVO_NAMES])
        self._root_q = self.plant.joint_qpos_address("root")
        self._torso = model.body("torso").id
        self._imu = model.site("imu").id
        self._drift_sign = 1.0
        self._episode_start_s = 0.0
        self._servo_offsets = self._per_servo(self.realism.servo_offsets_rad, 0.0)
        self._servo_signs = np.ones(len(SERVO_NAMES))
        if any(i >= len(SERVO_NAMES) for i in self.realism.reversed_servos):
            raise ValueError(f"the quadruped's servos are 0..7, got {self.realism.reversed_servos}")
        self._servo_signs[list(self.realism.reversed_servos)] = -1.0
        self._trims_rad = np.zeros(len(SERVO_NAMES))
        self._record_scale = np.ones(len(SERVO_NAMES))
        """Each servo's record direction over its record gain (what the board multiplies a
        set point by before the trim)."""
        self._servo_errors = bool(np.any(self._servo_offsets) or np.any(self._servo_signs < 0))
        self._weaken_servos(self._per_servo(self.realism.servo_strength, 1.0))
        factors = ("servo_stiffness", "servo_damping", "servo_torque")
        per_servo = {name: self._per_servo(getattr(self.realism, name), 1.0) for name in factors}
        self._scale_servos(self._actuators, per_servo)
        self._links = tuple(model.body(i).name for i in range(1, model.nbody))
        self._link_ids = np.arange(1, model.nbody)
        self._feet = np.array([model.geom(f"{leg}_foot_collision").id for leg in LEGS])
        self._scratch: mujoco.MjData | None = None
        self._prepare_randomization(self._actuators, self._links)

    @staticmethod
    def _per_servo(values: tuple[float, ...], none: float) -> np.ndarray:
        if not values:
            return np.full(len(SERVO_NAMES), none)
        if len(values) != len(SERVO_NAMES):
            raise ValueError(
                f"the quadruped needs {len(SERVO_NAMES)} per-servo values, got {values}"
            )
        return np.asarray(values, dtype=np.float64)

    def _weaken_servos(self, strength: np.ndarray) -> None:
        """Scale each servo's stiffness, damping and torque limit (a worn servo)."""
        if np.all(strength == 1.0):
            return
        model = self.plant.model
        model.actuator_gainprm[self._actuators, 0] *= strength
        model.actuator_biasprm[self._actuators, 1] *= strength
        model.actuator_biasprm[self._actuators, 2] *= strength
        self._nominal_forcerange[self._actuators] *= strength[:, None]
        model.actuator_forcerange[:] = self._nominal_forcerange

    def install_calibration(self, record: CalibrationRecord) -> None:
        """Apply the board's calibration record as its firmware does
        (``QuadrupedCalibration`` in firmware/lib): each servo's command is its set point
        (normalised) times its direction over its gain, plus its trim, kept in [-1, 1];
        the MCU subtracts the IMU's level offsets."""
        if record.robot != "quadruped":
            raise ValueError(f"a {record.robot} calibration record on the quadruped twin")
        values = record.values
        servos = range(len(SERVO_NAMES))
        trims = np.clip([values[f"servo_trim_{i}"] for i in servos], -0.5, 0.5)
        self._trims_rad = trims * np.asarray(self.mcu_config.servo_action_range_rad)
        directions = np.where([values[f"servo_direction_{i}"] < 0.0 for i in servos], -1.0, 1.0)
        gains = np.clip([values[f"servo_gain_{i}"] for i in servos], *SERVO_GAIN_LIMITS)
        self._record_scale = directions / gains
        self.mcu_config = replace(
            self.mcu_config,
            imu_pitch_offset_rad=values["imu_pitch_offset_rad"],
            imu_roll_offset_rad=values["imu_roll_offset_rad"],
        )
        self.mcu.config = self.mcu_config

    def _servo_targets(self, set_points: tuple[float, ...]) -> tuple[float, ...] | np.ndarray:
        """Where each joint is driven for the MCU's set points: through the record
        (direction, gain, trim; the command kept within the pulse's range), then the
        servo's mounting direction and its horn's offset."""
        calibrated = np.any(self._trims_rad) or np.any(self._record_scale != 1.0)
        if not self._servo_errors and not calibrated:
            return set_points
        home = np.asarray(self.mcu_config.servo_home_rad)
        span = np.asarray(self.mcu_config.servo_action_range_rad)
        pulse = self._record_scale * (np.asarray(set_points) - home) + self._trims_rad
        pulse = np.clip(pulse, -span, span)  # the board's command stays in [-1, 1]
        targets: np.ndarray = home + self._servo_signs * pulse + self._servo_offsets
        return targets

    # -- physics getters (dm_control style: names, not indices) ---------------------------
    def servo_angles(self) -> np.ndarray:
        """True joint angle of each servo in rad, in servo order."""
        angles: np.ndarray = self.plant.data.qpos[self._servo_q].copy()
        return angles

    def torso_position(self) -> np.ndarray:
        """World position of the torso's centre in m."""
        position: np.ndarray = self.plant.data.xpos[self._torso].copy()
        return position

    def torso_height(self) -> float:
        return float(self.plant.data.xpos[self._torso][2])

    def orientation(self) -> tuple[float, float, float]:
        """True (yaw, pitch, roll) of the IMU in rad, Z-Y-X Tait-Bryan angles."""
        r = self.plant.data.site_xmat[self._imu]  # row-major 3x3, body to world
        yaw = math.atan2(r[3], r[0])
        pitch = math.asin(max(-1.0, min(1.0, -r[6])))
        roll = math.atan2(r[7], r[8])
        return yaw, pitch, roll

    def fallen(self) -> bool:
        _, pitch, roll = self.orientation()
        tilted = abs(pitch) > TILT_LIMIT_RAD or abs(roll) > TILT_LIMIT_RAD
        return tilted or self.torso_height() < FALLEN_HEIGHT_M

    # -- sensors --------------------------------------------------------------------------
    def _read_servos(self) -> list[int]:
        cfg = self.mcu_config
        full = cfg.feedback_counts - 1
        home = np.asarray(cfg.servo_home_rad)
        exact = (self.servo_angles() - home) / cfg.feedback_half_rad
        counts = (exact + 1.0) * 0.5 * full
        if self.realism.arm_noise_counts:
            counts += self._rng.normal(0.0, self.realism.arm_noise_counts, counts.shape)
        return [int(c) for c in np.clip(np.rint(counts), 0, full)]

    def _read_imu(self) -> tuple[float, float, float]:
        yaw, pitch, roll = self.orientation()
        drift = self.realism.imu_drift_rad_s * (self.plant.data.time - self._episode_start_s)
        yaw += self._drift_sign * drift
        if self.realism.imu_pitch_bias_rad or self.realism.imu_roll_bias_rad:
            pitch += self.realism.imu_pitch_bias_rad
            roll += self.realism.imu_roll_bias_rad
        noise = self.realism.imu_noise_rad
        if noise:
            d_yaw, d_pitch, d_roll = self._rng.normal(0.0, noise, 3)
            yaw, pitch, roll = yaw + d_yaw, pitch + d_pitch, roll + d_roll
        return yaw, pitch, roll

    def _drive(self, set_points: tuple[float, ...], limp: bool) -> None:
        self.plant.data.ctrl[self._actuators] = self._servo_targets(set_points)
        flags = self.plant.model.opt.disableflags
        self.plant.model.opt.disableflags = flags | _ACTUATION if limp else flags & ~_ACTUATION

    def _tick(self) -> Reading:
        yaw, pitch, roll = self._read_imu()
        x, y, _ = self.plant.data.xpos[self._torso]
        tick: QuadrupedTick = self.mcu.tick(
            self.now_us(),
            self._read_servos(),
            yaw,
            pitch,
            roll,
            float(x),
            float(y),
            self.battery_voltage_v,
        )
        self._drive(tick.set_points_rad, tick.limp)
        return self._reading(tick.observation, tick.safety)

    # -- device interface ------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Reading:
        """New episode: stand the robot up if needed, hold the standing pose for 2 s of
        simulated time (the MCU streaming throughout), release the servos, return the first
        reading (yaw 0, Δyaw 0, Δd 0)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if seed is not None or not self._started or self.fallen():
            self._stand_up(restart_clock=seed is not None)
            self._started = True
        self._drift_sign = 1.0 if self._rng.random() < 0.5 else -1.0
        self._draw_episode(seed)
        self._draw_supply()
        self._episode_start_s = self.plant.data.time
        self._owed_s = 0.0
        self._drive(self.mcu.stop_servos(), limp=False)
        for _ in range(round(SERVO_STOP_S / QUADRUPED.control_period_s) - 1):
            self._tick_after(self._substeps)
        self.mcu.release_servos(self.now_us())
        return self._tick_after(self._substeps)

    def _apply_plant_draws(self, draws: dict[str, np.ndarray]) -> None:
        model = self.plant.model
        if "foot_friction" in draws:
            model.geom_friction[self._feet, 0] *= draws["foot_friction"][0]
        if "link_mass" in draws:
            # uniform density: the mass and inertia scale together, the centre stays
            model.body_mass[self._link_ids] *= draws["link_mass"]
            model.body_inertia[self._link_ids] *= draws["link_mass"][:, None]
            if self._scratch is None:
                self._scratch = mujoco.MjData(model)
            mujoco.mj_setConst(model, self._scratch)

    def _stand_up(self, restart_clock: bool) -> None:
        """Put the robot at the ``home`` keyframe with slightly perturbed joints. The device
        clock restarts at 0 only for a seeded reset (a fresh start, as the pendulum twin)."""
        time = self.plant.data.time
        self.plant.reset_to_keyframe("home")
        data = self.plant.data
        if not restart_clock:
            data.time = time
        if self.start_noise_rad:
            data.qpos[self._servo_q] += self._rng.normal(0.0, self.start_noise_rad, 8)
        mujoco.mj_forward(self.plant.model, data)
        self.mcu = QuadrupedMcu(self.mcu_config)
        self._seq = 0
        self._ack_seq = -1

    # -- actions ---------------------------------------------------------------------------
    def apply(self, action: Action) -> None:
        """Hand an action to the MCU now: it filters, maps and clamps it and the servos
        take the new set points at once (what the board does when an action arrives)."""
        values = np.asarray(action, dtype=np.float64).reshape(-1)
        set_points = self.mcu.on_action(values.tolist(), self.now_us())
        self.plant.data.ctrl[self._actuators] = self._servo_targets(set_points)
        self._ack_seq = self._seq
