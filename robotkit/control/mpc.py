"""A sampling model-predictive controller for the pendulum: the kit's upper reference.

Every control period it plans on a twin's own MuJoCo model, from the state the board
reports, by the cross-entropy method (CEM, the class of MJPC's sampling planners):

1. **Start.** The state is read off the observation: θ and the arm angle as reported, the
   velocities the board derives (averages over the last period) corrected by what the
   model said the period's end-minus-average velocity would be (the last plan's first
   period), and the servo set point the MCU reports. With ``clairvoyant`` the planner reads
   the twin's own physics and the latencies its noise generator will draw instead: a bound
   for a controller that knows everything, not a controller a board can run.
2. **Sample.** Plans are ``horizon_periods`` actions; each sample is the nominal plan plus
   Gaussian noise on knots ``knot_periods`` apart (linear in between, so plans are smooth),
   clipped to the MCU's soft limit (±0.9: a set point past it is a safety trip). A discrete
   twin's plans are action indices, drawn from per-period categorical distributions.
3. **Roll out.** All samples at once with ``mujoco.rollout``, through what lies between the
   host and the servo: the old set point holds for the latency, then the MCU's exponential
   filter moves it by ``α·(u − f)``, 12 physics substeps to the 60 ms period.
4. **Score.** The reward's own cost, θ² + 0.5·ω² per period with ω the period's average (as
   the board derives it), plus a penalty where that average nears the 2 rev/s spin limit.
5. **Refine and act.** The elites' mean and spread become the next iteration's sampling
   distribution; the best plan found is applied (its first action) and, shifted by one
   period, is the next period's nominal plan (the warm start).

Near the upright (``capture_angle_rad``) balance is handed to the kit's LQR with its Kalman
filter (:class:`robotkit.control.swingup.Balancer`), designed on the same twin model; on a
discrete twin the LQR's action is rounded to the nearest reachable command.

``robotkit rollout pendulum --policy mpc [--model twin://...] [--clairvoyant]`` runs it.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from robotkit.control.swingup import Balancer, SwingUpDesign
from robotkit.robots.pendulum import ARM_RANGE_RAD, ARM_SOFT_LIMIT, PENDULUM, SPIN_LIMIT_REV_S

_TWO_PI = 2.0 * math.pi
_DELTAS = np.array([action.command_delta for action in PENDULUM.discrete_actions])
"""The discrete actions' command steps (−0.2, −0.05, 0, 0.05, 0.2)."""


@dataclass(frozen=True)
class MpcDesign:
    """The planner's settings; the model and the MCU's figures come from the twin."""

    horizon_periods: int = 16
    """How far each plan looks ahead: 16 periods, 0.96 s, about one swing."""
    samples: int = 48
    """Plans rolled out per iteration."""
    iterations: int = 2
    """CEM iterations per control period."""
    elites: int = 6
    """The best plans of an iteration that set the next one's mean and spread."""
    knot_periods: int = 2
    """Continuous plans vary on knots this many periods apart (linear in between)."""
    initial_std: float = 0.6
    """Spread of the first iteration's samples about the nominal plan, in action units."""
    min_std: float = 0.05
    """The spread never shrinks below this."""
    action_limit: float = ARM_SOFT_LIMIT
    """Plans stay within ± this: the MCU halts the servo at a set point past ±0.9."""
    spin_margin_rev_s: float = 0.95 * SPIN_LIMIT_REV_S
    """A period's average |ω| above this is penalised (the MCU halts at 2 rev/s)."""
    spin_cost: float = 200.0
    """Penalty per rev/s above ``spin_margin_rev_s``, per period."""
    arm_cost: float = 0.0
    """Weight on the arm's angle² (rad) at each period's end: room to swing later."""
    energy_cost: float = 10.0
    """Weight on the pendulum's energy error at the horizon's end, squared, in units of
    m·g·l (hanging at rest: 2): the cost-to-go of a swing the horizon does not finish."""
    swing_levels: tuple[float, ...] = (-0.85, 0.0, 0.85)
    """Bang-bang proposals: plans that hold one of these, then switch once to another, are
    rolled out beside the samples in the first iteration (``SwingUpPlanner``'s family)."""
    switch_every: int = 2
    """The proposals switch at multiples of this many periods."""
    capture_angle_rad: float = 0.3
    """|θ| below which the LQR balances."""
    release_angle_rad: float = 0.9
    """|θ| above which planning takes over again."""
    planner_timestep_s: float = 0.005
    """Physics step of the planning model (the twin's own 5 ms by default)."""
    seed: int = 0
    """Seed of the planner's own sampling."""

    def __post_init__(self) -> None:
        if self.horizon_periods < 2 or self.samples < 2 or self.iterations < 1:
            raise ValueError("the MPC needs a horizon of 2+ periods, 2+ samples, 1+ iteration")
        if not 1 <= self.elites <= self.samples:
            raise ValueError(f"elites must lie in 1..samples, got {self.elites}")
        if self.knot_periods < 1:
            raise ValueError(f"knot_periods must be 1 or more, got {self.knot_periods}")


@dataclass(frozen=True)
class TwinModel:
    """What the planner knows of the twin it plans on: its MuJoCo model and its MCU's and
    link's figures (read off a twin built from ``--model``, then thrown away)."""

    model: mujoco.MjModel
    """The twin's MuJoCo model, its servo and pendulum as the realism sets them."""
    filter_alpha: float
    latency_s: float
    """The mean host-to-servo latency."""

    @classmethod
    def from_twin(cls, twin: Any) -> TwinModel:
        """From a :class:`~robotkit.devices.twin.pendulum.PendulumTwin` (its model copied)."""
        return cls(
            copy.deepcopy(twin.plant.model),
            twin.mcu_config.filter_alpha,
            twin.realism.action_latency_s,
        )


@dataclass(frozen=True)
class PlanStart:
    """Where a plan starts: the physics now and what the MCU holds."""

    qpos: np.ndarray
    """(arm, pendulum) angles in rad, the pendulum's 0 upright (MuJoCo's own coordinates)."""
    qvel: np.ndarray
    """Their velocities in rad/s."""
    set_point: float
    """The filtered servo command the servo holds now, in action units."""
    raw_command: float
    """The MCU's unfiltered command (a discrete action moves it by its step)."""
    latency_steps: np.ndarray | None = None
    """Physics steps of latency in each coming period (clairvoyant); None: the mean."""


@dataclass
class Plan:
    """The best plan found from one start, and what the model predicts under it."""

    actions: np.ndarray
    """One per period: action values (continuous) or indices (discrete)."""
    cost: float
    states: np.ndarray
    """Physics states (time, qpos, qvel) at every planning step."""


class MpcPlanner:
    """CEM over action plans, rolled out on ``twin``'s model (see the module's docstring)."""

    def __init__(self, design: MpcDesign, twin: TwinModel, discrete: bool = False) -> None:
        self.design = design
        self.discrete = discrete
        self.alpha = twin.filter_alpha
        self.model = copy.deepcopy(twin.model)
        self.model.opt.timestep = design.planner_timestep_s
        self.data = mujoco.MjData(self.model)
        self.substeps = max(1, round(PENDULUM.control_period_s / design.planner_timestep_s))
        self.mean_late = min(self.substeps, round(twin.latency_s / design.planner_timestep_s))
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._pendulum = 1 + int(self.model.joint("pendulum").qposadr[0])
        self._arm = 1 + int(self.model.joint("arm").qposadr[0])
        self._velocity = 1 + self.model.nq
        self._knots = _knot_weights(design.horizon_periods, design.knot_periods)
        self._rng = np.random.default_rng(design.seed)
        self._omega_n2, _ = _pendulum_figures(self.model)
        self._proposals = (
            _bang_bang(design) if not discrete else np.empty((0, design.horizon_periods))
        )
        self.nominal: np.ndarray | None = None
        """The plan the next period starts from (the last best, shifted)."""

    def reset(self) -> None:
        self.nominal = None

    # -- the pieces ---------------------------------------------------------------------
    def _initial_state(self, start: PlanStart) -> np.ndarray:
        mujoco.mj_resetData(self.model, self.data)
        arm, pendulum = self.model.joint("arm"), self.model.joint("pendulum")
        self.data.qpos[[arm.qposadr[0], pendulum.qposadr[0]]] = start.qpos
        self.data.qvel[[arm.dofadr[0], pendulum.dofadr[0]]] = start.qvel
        state = np.empty(mujoco.mj_stateSize(self.model, self._spec))
        mujoco.mj_getState(self.model, self.data, state, self._spec)
        return state

    def commands(self, plans: np.ndarray, start: PlanStart) -> tuple[np.ndarray, np.ndarray]:
        """Per period, the set point the MCU's filter reaches under each plan (count ×
        horizon), and how far each plan's commands go past the soft limit (its trips)."""
        count, horizon = plans.shape
        set_points = np.empty((count, horizon))
        trips = np.zeros(count)
        filtered = np.full(count, start.set_point)
        raw = np.full(count, start.raw_command)
        limit = self.design.action_limit
        for period in range(horizon):
            if self.discrete:
                raw = np.clip(raw + _DELTAS[plans[:, period].astype(int)], -1.0, 1.0)
            else:
                raw = plans[:, period]
            filtered = filtered + self.alpha * (raw - filtered)
            over = np.abs(filtered) > limit
            trips += over
            filtered = np.where(over, np.sign(filtered) * limit, filtered)
            raw = np.where(over, filtered, raw)  # the MCU clamps its command with the set point
            set_points[:, period] = filtered
        return set_points, trips

    def controls(self, set_points: np.ndarray, start: PlanStart) -> np.ndarray:
        """Servo targets (rad) at every physics step: each period's old set point for the
        latency, then the new one."""
        count, horizon = set_points.shape
        steps = self.substeps
        controls = np.empty((count, horizon * steps, 1))
        late = start.latency_steps
        previous = np.full(count, start.set_point)
        for period in range(horizon):
            first = period * steps
            delay = self.mean_late if late is None else int(late[period])
            controls[:, first : first + delay, 0] = (previous * ARM_RANGE_RAD)[:, None]
            controls[:, first + delay : first + steps, 0] = (set_points[:, period] * ARM_RANGE_RAD)[
                :, None
            ]
            previous = set_points[:, period]
        return controls

    def roll(self, plans: np.ndarray, start: PlanStart) -> tuple[np.ndarray, np.ndarray]:
        """(physics states at every step, soft-limit trips) of every plan."""
        set_points, trips = self.commands(plans, start)
        controls = self.controls(set_points, start)
        initial = self._initial_state(start)
        states, _ = rollout.rollout(self.model, self.data, initial[None, :], controls)
        result: np.ndarray = states
        return result, trips

    def cost(self, states: np.ndarray, trips: np.ndarray, start: PlanStart) -> np.ndarray:
        """The reward's own cost over the horizon, with ω each period's average."""
        ends = states[:, self.substeps - 1 :: self.substeps, self._pendulum]
        before = np.concatenate([np.full((len(ends), 1), start.qpos[1]), ends[:, :-1]], axis=1)
        theta = np.arctan2(np.sin(ends), np.cos(ends))
        omega = (ends - before) / PENDULUM.control_period_s / _TWO_PI
        design = self.design
        spin = np.maximum(0.0, np.abs(omega) - design.spin_margin_rev_s) * design.spin_cost
        arm = states[:, self.substeps - 1 :: self.substeps, self._arm]
        total: np.ndarray = (theta**2 + 0.5 * omega**2 + spin + design.arm_cost * arm**2).sum(
            axis=1
        )
        return total + trips * design.spin_cost + design.energy_cost * self._energy(states) ** 2

    def _energy(self, states: np.ndarray) -> np.ndarray:
        """The pendulum's energy at the horizon's end in units of m·g·l, 0 upright at rest
        (its kinetic part from its own joint's speed alone)."""
        end = states[:, -1]
        omega = end[:, self._velocity + self._pendulum - 1]
        energy: np.ndarray = np.cos(end[:, self._pendulum]) - 1.0 + 0.5 * omega**2 / self._omega_n2
        return energy

    # -- sampling -----------------------------------------------------------------------
    def _nominal(self, start: PlanStart) -> np.ndarray:
        horizon = self.design.horizon_periods
        if self.nominal is not None:
            return self.nominal
        if self.discrete:
            return np.full(horizon, len(_DELTAS) // 2)  # "stop"
        return np.full(horizon, start.set_point)

    def _sample_continuous(self, mean: np.ndarray, std: np.ndarray) -> tuple[np.ndarray, ...]:
        noise = self._rng.standard_normal((self.design.samples, len(std))) * std
        noise[0] = 0.0  # the mean itself competes
        limit = self.design.action_limit
        return np.clip(mean + noise @ self._knots.T, -limit, limit), noise

    def _sample_discrete(self, probabilities: np.ndarray) -> np.ndarray:
        count = self.design.samples
        cumulative = probabilities.cumsum(axis=1)
        draws = self._rng.random((count, len(probabilities), 1))
        plans = (draws > cumulative[None, :, :]).sum(axis=2)
        return np.minimum(plans, len(_DELTAS) - 1).astype(float)

    def plan(self, start: PlanStart) -> Plan:
        """The best plan from ``start``; it becomes the next period's nominal plan, shifted."""
        design = self.design
        nominal = self._nominal(start)
        best: Plan | None = None
        mean, std = nominal.astype(float), np.full(self._knots.shape[1], design.initial_std)
        probabilities = _categorical_about(nominal, spread=0.5)
        for _ in range(design.iterations):
            if self.discrete:
                plans = self._sample_discrete(probabilities)
                plans[0] = mean if best is None else best.actions
            else:
                plans, noise = self._sample_continuous(mean, std)
                if best is None and len(self._proposals):
                    plans = np.vstack([plans, self._proposals])
                    noise = np.vstack([noise, np.zeros((len(self._proposals), noise.shape[1]))])
            states, trips = self.roll(plans, start)
            costs = self.cost(states, trips, start)
            order = np.argsort(costs)
            if best is None or costs[order[0]] < best.cost:
                best = Plan(plans[order[0]].copy(), float(costs[order[0]]), states[order[0]])
            elites = order[: design.elites]
            if self.discrete:
                probabilities = 0.5 * probabilities + 0.5 * _frequencies(plans[elites])
            else:
                mean = plans[elites].mean(axis=0)
                std = np.maximum(noise[elites].std(axis=0), design.min_std)
        assert best is not None
        self.nominal = np.append(best.actions[1:], best.actions[-1])
        return best

    def first_period_correction(self, plan: Plan, start: PlanStart) -> np.ndarray:
        """What the model says the period's end velocities exceed its average velocities by
        under ``plan``'s first action (the board reports averages)."""
        end = plan.states[self.substeps - 1]
        arm, pendulum = self._arm, self._pendulum
        average = (end[[arm, pendulum]] - start.qpos) / PENDULUM.control_period_s
        velocity = self._velocity
        correction: np.ndarray = end[[velocity + arm - 1, velocity + pendulum - 1]] - average
        return correction


def _pendulum_figures(model: mujoco.MjModel) -> tuple[float, float]:
    """ω_n² = m·g·l / I of the pendulum about its joint, read off the model (its inertia
    from the mass matrix, m·g·l from the gravity torque lying horizontal); and I itself."""
    data = mujoco.MjData(model)
    dof = int(model.joint("pendulum").dofadr[0])
    data.qpos[model.joint("pendulum").qposadr[0]] = math.pi / 2
    mujoco.mj_forward(model, data)
    dense = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, dense)
    inertia = float(dense[dof, dof])
    weight = abs(float(data.qfrc_bias[dof]))
    return weight / inertia, inertia


def _bang_bang(design: MpcDesign) -> np.ndarray:
    """Plans that hold one level, then switch once to another (or never)."""
    horizon, levels = design.horizon_periods, design.swing_levels
    plans = [
        [first] * switch + [second] * (horizon - switch)
        for first in levels
        for second in levels
        for switch in range(design.switch_every, horizon + 1, design.switch_every)
        if first != second or switch == horizon
    ]
    return np.array(plans, dtype=float).reshape(-1, horizon)


def _knot_weights(horizon: int, every: int) -> np.ndarray:
    """(horizon × knots): linear interpolation from knots ``every`` periods apart."""
    knots = np.arange(0, horizon + every - 1, every, dtype=float)
    periods = np.arange(horizon, dtype=float)
    weights = np.zeros((horizon, len(knots)))
    for index in range(len(knots)):
        unit = np.zeros(len(knots))
        unit[index] = 1.0
        weights[:, index] = np.interp(periods, knots, unit)
    return weights


def _categorical_about(plan: np.ndarray, spread: float) -> np.ndarray:
    """Per period, ``1 − spread`` on ``plan``'s action and the rest spread evenly."""
    count = len(_DELTAS)
    probabilities = np.full((len(plan), count), spread / count)
    probabilities[np.arange(len(plan)), plan.astype(int)] += 1.0 - spread
    return probabilities


def _frequencies(plans: np.ndarray) -> np.ndarray:
    counts = np.stack([(plans == action).mean(axis=0) for action in range(len(_DELTAS))], axis=1)
    return counts


@dataclass
class PlanningTimes:
    """Wall-clock seconds of each planning call (the steps the LQR balances are not)."""

    seconds: list[float] = field(default_factory=list)

    def take(self) -> list[float]:
        taken, self.seconds = self.seconds, []
        return taken


class MpcController:
    """Plans the swing-up and catch, hands balance to the LQR near the upright.

    Use it as a policy: ``reset()`` at each episode's start, then ``act(observation)``
    (an array of one action value, or a discrete action index). ``clairvoyant_twin``: the
    twin being controlled, whose exact state and future latencies the planner then reads.
    """

    def __init__(
        self,
        twin: TwinModel,
        design: MpcDesign | None = None,
        discrete: bool = False,
        clairvoyant_twin: Any = None,
    ) -> None:
        self.design = design or MpcDesign()
        self.discrete = discrete
        self.planner = MpcPlanner(self.design, twin, discrete)
        balance = SwingUpDesign(latency_s=twin.latency_s, filter_alpha=twin.filter_alpha)
        self.balancer = Balancer(balance, twin.model)
        self.twin = clairvoyant_twin
        self.times = PlanningTimes()
        self.balancing = False
        self._correction: np.ndarray | None = None
        self._raw_command = 0.0
        self._previous_set_point: float | None = None

    def reset(self) -> None:
        """Start of an episode: forget the plan and the estimates."""
        self.planner.reset()
        self.balancing = False
        self._correction = None
        self._previous_set_point = None

    def act(self, observation: np.ndarray) -> Any:
        theta = math.atan2(float(observation[1]), float(observation[0]))
        omega = float(observation[2]) * _TWO_PI
        self._track_raw_command(float(observation[5]))
        if self.balancing and abs(theta) > self.design.release_angle_rad:
            self.balancing = False
        elif not self.balancing and abs(theta) < self.design.capture_angle_rad:
            self.balancing = True
            self.balancer.start(observation, theta, omega)
        if self.balancing:
            self.planner.reset()
            self._correction = None
            return self._balance(observation, theta)
        return self._plan(observation, theta, omega)

    def _track_raw_command(self, set_point: float) -> None:
        """The MCU's unfiltered command, which a discrete action moves: at an episode's start
        it equals the set point; after, the filter's step reveals it (f' = f + α(u − f))."""
        previous = self._previous_set_point
        if previous is None:
            self._raw_command = set_point
        elif set_point != previous:
            self._raw_command = previous + (set_point - previous) / self.planner.alpha
        self._previous_set_point = set_point

    def _balance(self, observation: np.ndarray, theta: float) -> Any:
        limit = self.design.action_limit  # the LQR's ±1 would trip the MCU's soft limit
        desired = min(limit, max(-limit, self.balancer.desired(observation, theta)))
        if not self.discrete:
            self.balancer.applied(desired)
            return np.array([desired], dtype=np.float32)
        reachable = np.clip(self._raw_command + _DELTAS, -1.0, 1.0)
        index = int(np.argmin(np.abs(reachable - desired)))
        self.balancer.applied(float(reachable[index]))
        return index

    def _start(self, observation: np.ndarray, theta: float, omega: float) -> PlanStart:
        if self.twin is not None:
            return clairvoyant_start(self.twin, self.design.horizon_periods, self.planner)
        velocity = np.array([observation[4], omega], dtype=float)
        if self._correction is not None:
            velocity += self._correction
        return PlanStart(
            qpos=np.array([observation[3], theta], dtype=float),
            qvel=velocity,
            set_point=float(observation[5]),
            raw_command=self._raw_command,
        )

    def _plan(self, observation: np.ndarray, theta: float, omega: float) -> Any:
        start = self._start(observation, theta, omega)
        began = time.perf_counter()
        plan = self.planner.plan(start)
        self.times.seconds.append(time.perf_counter() - began)
        self._correction = self.planner.first_period_correction(plan, start)
        if self.discrete:
            return int(plan.actions[0])
        return np.array([plan.actions[0]], dtype=np.float32)


def clairvoyant_start(twin: Any, periods: int, planner: MpcPlanner) -> PlanStart:
    """The twin's exact physics and MCU state now, and the latency (in the planner's steps)
    its generator will draw for each of the next ``periods`` actions: stepped on a copy,
    whose draws do not depend on the actions."""
    data = twin.plant.data
    arm = twin.plant.joint_qpos_address("arm")
    pendulum = twin.plant.joint_qpos_address("pendulum")
    arm_v = twin.plant.joint_dof_address("arm")
    pendulum_v = twin.plant.joint_dof_address("pendulum")
    future = copy.deepcopy(twin)
    drawn: list[float] = []
    draw = future.action_latency

    def recorded() -> float:
        drawn.append(draw())
        return drawn[-1]

    future.action_latency = recorded
    hold = np.zeros(1) if not twin.discrete else len(_DELTAS) // 2
    for _ in range(periods):
        future.step(hold)
    timestep = planner.design.planner_timestep_s
    steps = np.minimum(planner.substeps, np.maximum(0, np.round(np.array(drawn) / timestep)))
    return PlanStart(
        qpos=np.array([data.qpos[arm], data.qpos[pendulum]], dtype=float),
        qvel=np.array([data.qvel[arm_v], data.qvel[pendulum_v]], dtype=float),
        set_point=float(twin.mcu.filter.value),
        raw_command=float(twin.mcu.raw_command),
        latency_steps=steps.astype(int),
    )
