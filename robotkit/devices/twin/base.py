"""What every twin shares: its plant, the lockstep control period and real-time stepping."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from robotkit.devices.base import Action, Reading
from robotkit.devices.twin.plant import MujocoPlant
from robotkit.devices.twin.randomize import RANDOMIZE_KEYS, draw, episode_rng, labelled
from robotkit.devices.twin.realism import TwinRealism
from robotkit.mcu.core import SafetyFlag
from robotkit.robots.base import RobotSpec


@dataclass(frozen=True)
class UnitModel:
    """The model's figures per-episode draws scale, as the unit's realism left them: each
    episode starts from these, so draws never compound."""

    gainprm: np.ndarray
    biasprm: np.ndarray
    dof_damping: np.ndarray
    forcerange: np.ndarray
    """The torque limits before the supply's sag (``TwinBase._nominal_forcerange``)."""
    body_mass: np.ndarray
    body_inertia: np.ndarray
    geom_friction: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, forcerange: np.ndarray) -> UnitModel:
        return cls(
            gainprm=model.actuator_gainprm.copy(),
            biasprm=model.actuator_biasprm.copy(),
            dof_damping=model.dof_damping.copy(),
            forcerange=forcerange.copy(),
            body_mass=model.body_mass.copy(),
            body_inertia=model.body_inertia.copy(),
            geom_friction=model.geom_friction.copy(),
        )

    def restore(self, model: mujoco.MjModel, forcerange: np.ndarray) -> None:
        model.actuator_gainprm[:] = self.gainprm
        model.actuator_biasprm[:] = self.biasprm
        model.dof_damping[:] = self.dof_damping
        forcerange[:] = self.forcerange
        model.body_mass[:] = self.body_mass
        model.body_inertia[:] = self.body_inertia
        model.geom_friction[:] = self.geom_friction


class TwinBase:
    """A board's behaviour with a MuJoCo plant in place of the hardware.

    A robot's twin supplies :meth:`apply` (hand an action to its virtual MCU) and
    :meth:`_tick` (one stream tick: sample the sensors, let the MCU derive, return the
    reading), plus ``reset``. This class turns those into the device interface: one
    lockstep :meth:`step` per control period, and :meth:`advance`/:meth:`sample` for
    serving the twin in real time.
    """

    spec: RobotSpec
    camera = "front"

    def __init__(self, robot: str, realism: TwinRealism | None) -> None:
        self.realism = realism or TwinRealism()
        self.plant = MujocoPlant(robot)
        self._substeps = self.plant.substeps(self.spec.control_period_s)
        self._delay_steps = self._steps_for(self.realism.observation_delay_s)
        self._nominal_forcerange = self.plant.model.actuator_forcerange.copy()
        self._rng = np.random.default_rng()
        self._seq = 0
        self._ack_seq = -1
        self._owed_s = 0.0
        self._started = False
        self.realism.check_randomize(robot)
        self._base_realism = self.realism
        """The realism as given; with ``randomize`` ranges, ``realism`` is this episode's."""
        self._draw_rng = np.random.default_rng()
        self._unit_model: UnitModel | None = None
        self._servo_actuators = np.zeros(0, dtype=int)
        self._draw_labels: dict[str, tuple[str, ...]] = {"twin": ("",), "servo": (), "link": ()}
        self.randomized: dict[str, float] = {}
        """This episode's draws of the realism's ``randomize`` ranges, by key (``key.servo``
        or ``key.body`` for a per-servo or per-body key), as drawn: factors of the twin's
        own figures, offsets in rad. Empty without ranges. The env hands it on as
        ``info["randomized"]``."""

    # -- for the robot's twin ---------------------------------------------------------------
    def apply(self, action: Action) -> None:
        """Hand an action to the MCU now (what the board does when an action arrives); the
        twin then counts it as applied (``ack_seq``)."""
        raise NotImplementedError

    def _tick(self) -> Reading:
        raise NotImplementedError

    def _uniform(self, low: float, high: float) -> float:
        """One uniform draw from the twin's generator (a twin may draw from a faster source)."""
        return float(self._rng.uniform(low, high))

    def _normal(self) -> float:
        """One standard normal draw from the twin's generator."""
        return float(self._rng.standard_normal())

    def _draw_supply(self) -> None:
        """A new episode's supply: the servos' torque limits scaled by a factor from
        ``[1 − supply_sag, 1]`` (``TwinRealism.supply_sag``)."""
        factor = 1.0
        if self.realism.supply_sag:
            factor = self._uniform(1.0 - self.realism.supply_sag, 1.0)
        self.supply_factor = factor
        self.plant.model.actuator_forcerange[:] = self._nominal_forcerange * factor

    def _scale_servos(self, actuators: np.ndarray, per_servo: dict[str, np.ndarray]) -> None:
        """Scale servos' stiffness (kp), viscous damping (kv and their joints' damping) and
        torque limits by per-servo factors (``TwinRealism.servo_stiffness`` and so on)."""
        model = self.plant.model
        stiffness, damping = per_servo["servo_stiffness"], per_servo["servo_damping"]
        torque = per_servo["servo_torque"]
        dofs = model.jnt_dofadr[model.actuator_trnid[actuators, 0]]
        model.actuator_gainprm[actuators, 0] *= stiffness
        model.actuator_biasprm[actuators, 1] *= stiffness
        model.actuator_biasprm[actuators, 2] *= damping
        model.dof_damping[dofs] *= damping
        self._nominal_forcerange[actuators] *= torque[:, None]
        model.actuator_forcerange[:] = self._nominal_forcerange

    # -- domain randomisation (``robotkit.devices.twin.randomize``) --------------------------
    def _prepare_randomization(self, actuators: np.ndarray, links: tuple[str, ...]) -> None:
        """At the end of a twin's ``__init__``: the servos (actuator ids, in servo order)
        and bodies (names) that per-servo and per-body draws go to, and the unit's model
        figures that every episode's draws start from."""
        model = self.plant.model
        self._servo_actuators = actuators
        servos = tuple(model.actuator(int(i)).name for i in actuators)
        self._draw_labels = {"twin": ("",), "servo": servos, "link": links}
        if self.realism.randomize:
            self._unit_model = UnitModel.of(model, self._nominal_forcerange)

    def _draw_episode(self, seed: int | None) -> None:
        """A reset's draws (before the supply's): from a generator spawned from ``seed``,
        or the next ones of the last seeded generator; applied on the unit's figures."""
        if self._unit_model is None:
            return
        if seed is not None:
            self._draw_rng = episode_rng(seed)
        sizes = {per: len(names) for per, names in self._draw_labels.items()}
        draws = draw(self._base_realism.randomize, self._draw_rng, sizes)
        self._unit_model.restore(self.plant.model, self._nominal_forcerange)
        self._apply_servo_draws(draws)
        self._apply_realism_draws(draws)
        self._apply_plant_draws(draws)
        self.randomized = labelled(draws, self._draw_labels)

    def _apply_servo_draws(self, draws: dict[str, np.ndarray]) -> None:
        factors = ("servo_stiffness", "servo_damping", "servo_torque")
        if not any(name in draws for name in factors):
            return
        ones = np.ones(len(self._servo_actuators))
        self._scale_servos(self._servo_actuators, {n: draws.get(n, ones) for n in factors})

    def _apply_realism_draws(self, draws: dict[str, np.ndarray]) -> None:
        """The link's and sensors' draws: this episode's ``realism``."""
        base = self._base_realism
        changes: dict[str, float] = {}
        for key, values in draws.items():
            spec = RANDOMIZE_KEYS[key]
            if spec.realism:
                figure = float(getattr(base, key))
                value = float(values[0])
                changes[key] = figure + value if spec.offset else figure * value
        if changes:
            self.realism = replace(base, **changes)  # type: ignore[arg-type]
            self._delay_steps = self._steps_for(self.realism.observation_delay_s)

    def _apply_plant_draws(self, draws: dict[str, np.ndarray]) -> None:
        """The robot's own draws on its model (lengths, masses, friction)."""

    def action_latency(self) -> float:
        """The next action's latency in seconds (uniform jitter, or log-normal)."""
        realism = self.realism
        if realism.latency_sigma:
            return realism.action_latency_s * math.exp(realism.latency_sigma * self._normal())
        latency = realism.action_latency_s
        if realism.action_jitter_s:
            latency += self._uniform(-realism.action_jitter_s, realism.action_jitter_s)
        return latency

    def observation_delay_steps(self) -> int:
        """Physics steps between the sensors' sample and the period's end, this period."""
        realism = self.realism
        if realism.observation_delay_sigma and realism.observation_delay_s:
            delay = realism.observation_delay_s * math.exp(
                realism.observation_delay_sigma * self._normal()
            )
            return self._steps_for(delay)
        return self._delay_steps

    # -- shared -----------------------------------------------------------------------------
    def now_us(self) -> int:
        return round(self.plant.data.time * 1e6)

    def _steps_for(self, seconds: float) -> int:
        """Whole physics steps in ``seconds``, at most one control period's worth."""
        return min(self._substeps, max(0, round(seconds / self.plant.timestep_s)))

    def _reading(self, observation: tuple[float, ...], safety: SafetyFlag) -> Reading:
        """The next observation message: numbered, stamped, acknowledging the last action."""
        self._seq += 1
        return Reading(
            observation=np.asarray(observation, dtype=np.float32),
            device_time_us=self.now_us(),
            seq=self._seq,
            ack_seq=self._ack_seq,
            safety=safety,
        )

    def _tick_after(self, steps: int) -> Reading:
        self.plant.step(steps)
        return self._tick()

    def step(self, action: Action) -> Reading:
        """One control period: the action reaches the MCU after the (jittered) latency, the
        servos move, and the period ends with a stream tick (sampled ``observation_delay_s``
        before its end)."""
        latency_steps = self._steps_for(self.action_latency())
        self.plant.step(latency_steps)
        self.apply(action)
        sample_steps = max(0, self._substeps - latency_steps - self.observation_delay_steps())
        reading = self._tick_after(sample_steps)
        self.plant.step(self._substeps - latency_steps - sample_steps)
        return reading

    # -- real time (``robotkit sim-device`` without --lockstep) -----------------------------
    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass (whole physics steps; the rest is owed)."""
        self._owed_s += seconds
        steps = math.floor(self._owed_s / self.plant.timestep_s + 1e-9)
        if steps > 0:
            self.plant.step(steps)
            self._owed_s -= steps * self.plant.timestep_s

    def sample(self) -> Reading:
        """A stream tick now: the MCU samples, derives and runs its safety loop."""
        return self._tick()

    def render(self) -> np.ndarray:
        return self.plant.render(camera=self.camera)

    def show(self) -> None:
        """The current state in MuJoCo's viewer window (``render_mode="human"``)."""
        self.plant.show()

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far (empty when the physics is healthy)."""
        return self.plant.warnings()

    def close(self) -> None:
        self.plant.close()
