"""A sampling model-predictive controller for the pendulum: the kit's upper reference.

Every control period it plans on a twin's own MuJoCo model, from the state the board
reports, by the cross-entropy method (CEM, the class of MJPC's sampling planners):

1. **Start.** The state is read off the observation: θ and the arm angle as reported, the
   velocities the board derives (averages over the last period) corrected by what the
   model said the period's end-minus-average velocity would be (the last plan's first
   period), and the servo set point the MCU reports. With ``clairvoyant`` the planner reads
   the twin's own physics, the latencies its noise generator will draw and the servo's
   target instead, and plans on the model the twin drew for the episode (a sagging
   supply's torque, randomised draws): a bound for a controller that knows everything,
   not a controller a board can run.
2. **Sample.** Plans are ``horizon_periods`` actions; each sample is the nominal plan plus
   Gaussian noise on knots ``knot_periods`` apart (linear in between, so plans are smooth),
   clipped to the MCU's soft limit (±0.9: a set point past it is a safety trip). A discrete
   twin's plans are action indices, drawn from per-period categorical distributions.
3. **Roll out.** All samples at once with ``mujoco.rollout``, through what lies between the
   host and the servo: the old set point holds for the latency, then the MCU's exponential
   filter moves it by ``α·(u − f)`` (a move inside the servo's deadband is ignored, as the
   servo ignores it), 6 physics substeps of 10 ms to the 60 ms period.
4. **Score.** The reward's own cost, θ² + 0.5·ω² per period with ω the period's average (as
   the board derives it), plus a penalty where that average nears the 2 rev/s spin limit.
   A plan that reaches the catch (``capture_angle_rad``) is scored as the LQR will fly it
   from there, not by its own open-loop rest: its cost up to the catch, then the LQR's
   clipped closed loop on the linear balance model (:meth:`MpcPlanner.catch_cost`), and
   for the cheapest few catches the LQR flown on the nonlinear model itself
   (:meth:`MpcPlanner.fly_catch`), which charges a catch the LQR would drop as a miss.
   So the search looks for the earliest catch the LQR can hold.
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

from robotkit.control.swingup import (
    ARM,
    ARM_VELOCITY,
    PENDULUM_ANGLE,
    PENDULUM_VELOCITY,
    SET_POINT,
    Balancer,
    SwingUpDesign,
)
from robotkit.robots.pendulum import ARM_RANGE_RAD, ARM_SOFT_LIMIT, PENDULUM, SPIN_LIMIT_REV_S

_TWO_PI = 2.0 * math.pi
_ACTIONS = len(PENDULUM.discrete_actions)
"""How many discrete actions there are (5); their steps are the twin's (``TwinModel``)."""


@dataclass(frozen=True)
class MpcDesign:
    """The planner's settings; the model and the MCU's figures come from the twin."""

    horizon_periods: int = 30
    """How far each plan looks ahead: 30 periods, 1.8 s, a swing-up's last swing and its
    catch (16, one swing, missed half the catches that 30 makes)."""
    samples: int = 48
    """Plans rolled out per iteration."""
    iterations: int = 2
    """CEM iterations per control period."""
    elites: int = 6
    """The best plans of an iteration that set the next one's mean and spread."""
    knot_periods: int = 3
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
    switch_every: int = 3
    """The proposals switch at multiples of this many periods."""
    capture_angle_rad: float = 0.3
    """|θ| below which the LQR balances."""
    catch_value: bool = True
    """Score a plan that reaches ``capture_angle_rad`` as the LQR will fly it from there: its
    cost up to the catch plus the LQR's closed-loop cost-to-go of the reward from the state
    it reaches (a quadratic form, :func:`catch_value_matrix`), not the rest of the open-loop
    plan, which the LQR will not fly."""
    catch_periods: int = 20
    """Periods of the LQR's clipped closed loop simulated from a catch (then x'·P·x)."""
    catch_checks: int = 8
    """The cheapest catches of each iteration flown again by the LQR on the nonlinear
    model (:meth:`MpcPlanner.fly_catch`); 0: the linear closed loop's figure only."""
    release_angle_rad: float = 0.9
    """|θ| above which planning takes over again."""
    planner_timestep_s: float = 0.01
    """Physics step of the planning model: 10 ms, twice the twin's own 5 ms (a plan's θ
    stays within about 0.01 rad of the 5 ms model's over 30 periods), so that the 30-period
    horizon costs what 16 periods at 5 ms did."""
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
    servo_deadband_rad: float = 0.0
    """The servo ignores a new set point this close to the one it holds
    (``TwinRealism.servo_deadband_rad``: ``twin://hardware``'s 0.5°, a 5 µs pulse)."""
    command_deltas: tuple[float, ...] = PENDULUM.discrete_steps
    """The discrete actions' command steps, as the twin's MCU executes them."""

    @classmethod
    def from_twin(cls, twin: Any) -> TwinModel:
        """From a :class:`~robotkit.devices.twin.pendulum.PendulumTwin` (its model copied)."""
        return cls(
            copy.deepcopy(twin.plant.model),
            twin.mcu_config.filter_alpha,
            twin.realism.action_latency_s,
            twin.realism.servo_deadband_rad,
            tuple(twin.mcu_config.command_deltas),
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
    servo_target: float | None = None
    """The servo's own target now, in rad (clairvoyant: inside the deadband it can lag the
    set point); None: the set point's."""


@dataclass
class Plan:
    """The best plan found from one start, and what the model predicts under it."""

    actions: np.ndarray
    """One per period: action values (continuous) or indices (discrete)."""
    cost: float
    states: np.ndarray
    """Physics states (time, qpos, qvel) at every planning step."""


@dataclass(frozen=True)
class Rollouts:
    """What :meth:`MpcPlanner.roll` predicts for a batch of plans."""

    states: np.ndarray
    """Physics states (time, qpos, qvel) of each plan at every planning step."""
    set_points: np.ndarray
    """The filtered set point of each plan in each period (count × horizon)."""
    over: np.ndarray
    """Whether each plan's set point went past the soft limit in each period (a trip)."""

    @property
    def trips(self) -> np.ndarray:
        """Soft-limit trips of each plan."""
        trips: np.ndarray = self.over.sum(axis=1)
        return trips


class MpcPlanner:
    """CEM over action plans, rolled out on ``twin``'s model (see the module's docstring)."""

    def __init__(self, design: MpcDesign, twin: TwinModel, discrete: bool = False) -> None:
        self.design = design
        self.discrete = discrete
        self.alpha = twin.filter_alpha
        self.deadband = twin.servo_deadband_rad
        self.deltas = np.array(twin.command_deltas)
        self._balance_design = SwingUpDesign(
            latency_s=twin.latency_s, filter_alpha=twin.filter_alpha
        )
        self.use_model(twin.model)
        self.substeps = max(1, round(PENDULUM.control_period_s / design.planner_timestep_s))
        self.mean_late = min(self.substeps, round(twin.latency_s / design.planner_timestep_s))
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._pendulum = 1 + int(self.model.joint("pendulum").qposadr[0])
        self._arm = 1 + int(self.model.joint("arm").qposadr[0])
        self._velocity = 1 + self.model.nq
        self._knots = _knot_weights(design.horizon_periods, design.knot_periods)
        self._rng = np.random.default_rng(design.seed)
        self._proposals = (
            _bang_bang(design) if not discrete else np.empty((0, design.horizon_periods))
        )
        self.nominal: np.ndarray | None = None
        """The plan the next period starts from (the last best, shifted)."""

    def reset(self) -> None:
        self.nominal = None

    def use_model(self, model: mujoco.MjModel) -> None:
        """Plan on a copy of ``model`` from now on, at the planner's own physics step: a
        clairvoyant planner takes the twin's model of each episode (its supply's sag and
        any randomised draws). The LQR that balances once a plan is caught is designed on
        it too: a gain made for another pendulum or servo may drop its catches."""
        self.model = copy.deepcopy(model)
        self.model.opt.timestep = self.design.planner_timestep_s
        self.data = mujoco.MjData(self.model)
        self._omega_n2, _ = _pendulum_figures(self.model)
        self.balancer = Balancer(self._balance_design, model)
        """The LQR that balances once the plan is caught (designed on the model planned on)."""
        self._catch = catch_value_matrix(self.balancer)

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
        horizon), and how many periods each plan's commands go past the soft limit (its
        trips)."""
        set_points, over = self._commands(plans, start)
        trips: np.ndarray = over.sum(axis=1).astype(float)
        return set_points, trips

    def _commands(self, plans: np.ndarray, start: PlanStart) -> tuple[np.ndarray, np.ndarray]:
        """(set points, whether each period's went past the soft limit), count × horizon."""
        count, horizon = plans.shape
        set_points = np.empty((count, horizon))
        trips = np.zeros((count, horizon), dtype=bool)
        filtered = np.full(count, start.set_point)
        raw = np.full(count, start.raw_command)
        limit = self.design.action_limit
        for period in range(horizon):
            if self.discrete:
                raw = np.clip(raw + self.deltas[plans[:, period].astype(int)], -1.0, 1.0)
            else:
                raw = plans[:, period]
            filtered = filtered + self.alpha * (raw - filtered)
            over = np.abs(filtered) > limit
            trips[:, period] = over
            filtered = np.where(over, np.sign(filtered) * limit, filtered)
            raw = np.where(over, filtered, raw)  # the MCU clamps its command with the set point
            set_points[:, period] = filtered
        return set_points, trips

    def controls(self, set_points: np.ndarray, start: PlanStart) -> np.ndarray:
        """Servo targets (rad) at every physics step: each period's old target for the
        latency, then the new set point's, unless it lies inside the servo's deadband of
        the target held."""
        count, horizon = set_points.shape
        steps = self.substeps
        controls = np.empty((count, horizon * steps, 1))
        late = start.latency_steps
        held = start.set_point * ARM_RANGE_RAD if start.servo_target is None else start.servo_target
        previous = np.full(count, held)
        for period in range(horizon):
            first = period * steps
            delay = self.mean_late if late is None else int(late[period])
            target = set_points[:, period] * ARM_RANGE_RAD
            if self.deadband:
                target = np.where(np.abs(target - previous) < self.deadband, previous, target)
            controls[:, first : first + delay, 0] = previous[:, None]
            controls[:, first + delay : first + steps, 0] = target[:, None]
            previous = target
        return controls

    def roll(self, plans: np.ndarray, start: PlanStart) -> Rollouts:
        """Every plan's physics states at every step, set points and soft-limit trips."""
        set_points, over = self._commands(plans, start)
        controls = self.controls(set_points, start)
        initial = self._initial_state(start)
        states, _ = rollout.rollout(self.model, self.data, initial[None, :], controls)
        return Rollouts(states, set_points, over)

    def cost(self, rolled: Rollouts, start: PlanStart) -> np.ndarray:
        """The reward's own cost over the horizon, with ω each period's average, plus the
        penalties; a plan that reaches the catch is charged to it, then the LQR's
        cost-to-go from there (``catch_value``)."""
        states = rolled.states
        design = self.design
        steps = self.substeps
        ends = states[:, steps - 1 :: steps, self._pendulum]
        before = np.concatenate([np.full((len(ends), 1), start.qpos[1]), ends[:, :-1]], axis=1)
        theta = np.arctan2(np.sin(ends), np.cos(ends))
        omega = (ends - before) / PENDULUM.control_period_s / _TWO_PI
        spin = np.maximum(0.0, np.abs(omega) - design.spin_margin_rev_s) * design.spin_cost
        arm = states[:, steps - 1 :: steps, self._arm]
        stage = theta**2 + 0.5 * omega**2 + spin + design.arm_cost * arm**2
        stage += rolled.over * design.spin_cost
        total: np.ndarray = stage.sum(axis=1) + design.energy_cost * self._energy(states) ** 2
        if not design.catch_value:
            return total
        caught = np.abs(theta) < design.capture_angle_rad
        plans = np.flatnonzero(caught.any(axis=1))
        if not len(plans):
            return total
        period = caught[plans].argmax(axis=1)
        end = states[plans, (period + 1) * steps - 1]
        velocity = self._velocity
        x = np.empty((len(plans), 5))
        x[:, ARM] = end[:, self._arm]
        x[:, PENDULUM_ANGLE] = theta[plans, period]
        x[:, ARM_VELOCITY] = end[:, velocity + self._arm - 1]
        x[:, PENDULUM_VELOCITY] = end[:, velocity + self._pendulum - 1]
        x[:, SET_POINT] = rolled.set_points[plans, period]
        to_catch = np.cumsum(stage[plans], axis=1)[np.arange(len(plans)), period]
        to_catch -= stage[plans, period]  # the catch's own period is the value's first term
        total[plans] = to_catch + self.catch_cost(x)
        if design.catch_checks:
            # the cheapest catches are flown again, by the LQR on the nonlinear model
            flown = np.argsort(total[plans])[: design.catch_checks]
            rows = plans[flown]
            physics = states[rows, (period[flown] + 1) * steps - 1]
            set_point = rolled.set_points[rows, period[flown]]
            total[rows] = to_catch[flown] + self.fly_catch(physics, set_point)
        return total

    def _balance_state(self, physics: np.ndarray, set_point: np.ndarray) -> np.ndarray:
        """The LQR's state (arm, θ, their velocities, set point) of physics states."""
        velocity = self._velocity
        x = np.empty((len(physics), 5))
        x[:, ARM] = physics[:, self._arm]
        pendulum = physics[:, self._pendulum]
        x[:, PENDULUM_ANGLE] = np.arctan2(np.sin(pendulum), np.cos(pendulum))
        x[:, ARM_VELOCITY] = physics[:, velocity + self._arm - 1]
        x[:, PENDULUM_VELOCITY] = physics[:, velocity + self._pendulum - 1]
        x[:, SET_POINT] = set_point
        return x

    def fly_catch(self, physics: np.ndarray, set_point: np.ndarray) -> np.ndarray:
        """The reward's cost from caught physics states (n × state size) on, under the LQR
        fed the exact state, with the action clipped and through the MCU's filter and the
        latency, on the planning model itself for ``catch_periods``; then x'·P·x. A catch
        it drops past ``release_angle_rad`` is charged a hanging, spinning pendulum's cost
        for every period left."""
        design, steps = self.design, self.substeps
        limit = design.action_limit
        cap = math.pi**2 + 0.5 * SPIN_LIMIT_REV_S**2
        total = np.zeros(len(physics))
        dropped = np.zeros(len(physics), dtype=bool)
        state = physics
        for _ in range(design.catch_periods):
            x = self._balance_state(state, set_point)
            dropped |= np.abs(x[:, PENDULUM_ANGLE]) > design.release_angle_rad
            stage = x[:, PENDULUM_ANGLE] ** 2 + 0.5 * (x[:, PENDULUM_VELOCITY] / _TWO_PI) ** 2
            total += np.where(dropped, cap, stage)
            action = np.clip(-(x @ self.balancer.gain.T)[:, 0], -limit, limit)
            new = set_point + self.alpha * (action - set_point)
            controls = np.empty((len(physics), steps, 1))
            controls[:, : self.mean_late, 0] = (set_point * ARM_RANGE_RAD)[:, None]
            controls[:, self.mean_late :, 0] = (new * ARM_RANGE_RAD)[:, None]
            set_point = new
            rolled, _ = rollout.rollout(self.model, self.data, state, controls)
            state = rolled[:, -1]
        x = self._balance_state(state, set_point)
        value: np.ndarray = np.einsum("ni,ij,nj->n", x, self._catch, x)
        return total + np.where(dropped, cap * design.horizon_periods, np.minimum(value, cap))

    def catch_cost(self, x: np.ndarray) -> np.ndarray:
        """The reward's cost from caught states ``x`` (n × 5: arm, θ, their velocities in
        rad/s, set point) on, under the LQR: its closed loop on the balance model with the
        action clipped to ``action_limit`` (as the controller clips it) for
        ``catch_periods``, then x'·P·x (:func:`catch_value_matrix`). A catch the clipped
        LQR loses grows without bound on the linear model: each period's cost is capped at
        a hanging, spinning pendulum's."""
        model, gain, limit = self.balancer.model, self.balancer.gain, self.design.action_limit
        total = np.zeros(len(x))
        cap = math.pi**2 + 0.5 * SPIN_LIMIT_REV_S**2
        for _ in range(self.design.catch_periods):
            stage = x[:, PENDULUM_ANGLE] ** 2 + 0.5 * (x[:, PENDULUM_VELOCITY] / _TWO_PI) ** 2
            total += np.minimum(stage, cap)
            action = np.clip(-(x @ gain.T), -limit, limit)
            x = x @ model.a.T + action @ model.b.T
            x = np.clip(x, -1e3, 1e3)
        value: np.ndarray = np.einsum("ni,ij,nj->n", x, self._catch, x)
        return total + np.minimum(value, cap * self.design.horizon_periods)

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
            return np.full(horizon, _ACTIONS // 2)  # "stop"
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
        return np.minimum(plans, _ACTIONS - 1).astype(float)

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
            rolled = self.roll(plans, start)
            costs = self.cost(rolled, start)
            order = np.argsort(costs)
            if best is None or costs[order[0]] < best.cost:
                best = Plan(plans[order[0]].copy(), float(costs[order[0]]), rolled.states[order[0]])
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


def catch_value_matrix(balancer: Balancer, iterations: int = 100_000) -> np.ndarray:
    """P of the reward's cost-to-go x'·P·x under the LQR from a caught state x (arm, θ,
    their velocities in rad/s, set point): P = Q + A_cl'·P·A_cl on the balance model's
    closed loop A_cl = A − B·K, Q the reward's θ² + 0.5·(ω / 2π)² per period."""
    closed = balancer.model.a - balancer.model.b @ balancer.gain
    q = np.zeros((5, 5))
    q[PENDULUM_ANGLE, PENDULUM_ANGLE] = 1.0
    q[PENDULUM_VELOCITY, PENDULUM_VELOCITY] = 0.5 / _TWO_PI**2
    p = q.copy()
    for _ in range(iterations):
        updated = q + closed.T @ p @ closed
        if np.allclose(updated, p, rtol=1e-12, atol=1e-14):
            return updated
        p = updated
    raise ArithmeticError("the LQR's closed loop is not stable: no cost-to-go")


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
    count = _ACTIONS
    probabilities = np.full((len(plan), count), spread / count)
    probabilities[np.arange(len(plan)), plan.astype(int)] += 1.0 - spread
    return probabilities


def _frequencies(plans: np.ndarray) -> np.ndarray:
    counts = np.stack([(plans == action).mean(axis=0) for action in range(_ACTIONS)], axis=1)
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
    twin being controlled, whose exact state and future latencies the planner then reads;
    ``reset()`` then comes after the twin's own reset, whose model it plans on.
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
        if self.twin is not None:  # the model the twin drew at its reset, LQR and all
            self.planner.use_model(self.twin.plant.model)

    @property
    def balancer(self) -> Balancer:
        """The planner's LQR (a clairvoyant planner's is redesigned for each episode's model)."""
        return self.planner.balancer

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
        reachable = np.clip(self._raw_command + self.planner.deltas, -1.0, 1.0)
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
    hold = np.zeros(1) if not twin.discrete else _ACTIONS // 2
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
        servo_target=float(data.ctrl[0]),
    )
