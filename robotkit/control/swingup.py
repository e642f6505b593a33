"""A model-based swing-up and balance controller for the pendulum: the kit's reference.

It is designed from the twin's own MuJoCo model, not tuned by hand:

- **Balance** is a discrete-time LQR over one 60 ms control period. The period's linear map
  is composed from MuJoCo's finite-difference derivatives of one 5 ms physics step
  (``mujoco.mjd_transitionFD``) at the upright, and includes what lies between the host and
  the servo: the action arrives ``latency`` into the period (the old set point holds until
  then), and the MCU's exponential filter moves the set point by ``α·(u − f)``. The state is
  (arm angle, pendulum angle, their velocities, filtered set point); a steady-state Kalman
  filter on the same model estimates it from the quantised angles the board reports.
- **Swing-up** plans on the same model, nonlinear this time: every control period it rolls
  the twin's MuJoCo model out (``mujoco.rollout``) under a few dozen set-point plans, one
  swing ahead, and applies the first step of the plan whose predicted cost (the reward's own
  θ² + 0.5·ω²) is least (:class:`SwingUpPlanner`). Energy pumping (Åström and Furuta 2000,
  and a phase-advanced variant) was tried first: through this servo's lag and the MCU's
  filter it stalls at about −0.4·m·g·l below the upright's energy, even fed the true state.

``robotkit rollout pendulum --policy swing-up`` runs it; its returns on each realism preset
are the best-known bound of what "solved" can mean there (``docs/training.md``).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from robotkit.devices.twin.plant import MujocoPlant
from robotkit.devices.twin.realism import TwinRealism
from robotkit.mcu.pendulum import PendulumMcuConfig
from robotkit.robots.pendulum import ARM_RANGE_RAD, PENDULUM

ARM, PENDULUM_ANGLE, ARM_VELOCITY, PENDULUM_VELOCITY, SET_POINT = range(5)
"""Indices of the controller's state vector."""


@dataclass(frozen=True)
class SwingUpDesign:
    """The choices behind the controller; the gains follow from them and the model."""

    latency_s: float = TwinRealism().action_latency_s
    """Host-to-servo delay assumed by the balance model (the default twin's mean)."""
    filter_alpha: float = PendulumMcuConfig().filter_alpha
    """The MCU's exponential filter coefficient."""
    state_cost: tuple[float, float, float, float, float] = (2.0, 40.0, 0.05, 0.5, 0.0)
    """LQR weights on (arm, θ, arm velocity, dθ/dt, set point); θ dominates, as in the reward."""
    action_cost: float = 1.0
    """LQR weight on the raw action."""
    capture_angle_rad: float = 0.5
    """|θ| below which balance takes over from the swing-up."""
    release_angle_rad: float = 0.9
    """|θ| above which the swing-up takes over again."""
    swing_levels: tuple[float, ...] = (-0.85, 0.0, 0.85)
    """Set points the swing-up plans with, in action units (inside the 0.9 soft limit)."""
    horizon_periods: int = 16
    """How far the swing-up plans ahead: 16 periods, about one swing (0.96 s)."""
    switch_every: int = 2
    """Each plan holds one set point, then switches once to another, at a multiple of this."""
    planner_timestep_s: float = 0.01
    """Physics step of the planning model (the twin steps at 5 ms; 10 ms halves the cost)."""


@dataclass(frozen=True)
class PendulumModel:
    """What the controller knows of the pendulum, all read off the MuJoCo model."""

    a: np.ndarray
    """One control period's state map (5 × 5)."""
    b: np.ndarray
    """One control period's action map (5 × 1)."""


def linearise(design: SwingUpDesign, twin_model: mujoco.MjModel | None = None) -> PendulumModel:
    """The twin's pendulum, linearised at the upright and composed over one control period.

    ``twin_model``: a twin's own MuJoCo model (a fitted one's, say; it is copied, not
    changed); default the pendulum's ``scene.xml``."""
    model = MujocoPlant("pendulum").model if twin_model is None else copy.deepcopy(twin_model)
    data = mujoco.MjData(model)
    arm_v = int(model.joint("arm").dofadr[0])
    pend_v = int(model.joint("pendulum").dofadr[0])
    timestep = float(model.opt.timestep)
    mujoco.mj_resetData(model, data)
    # Coulomb friction has no derivative at rest; it is left to the feedback to overcome
    # (off in this plant only, which is thrown away after).
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    mujoco.mj_forward(model, data)
    nv = model.nv
    step_a = np.zeros((2 * nv, 2 * nv))
    step_b = np.zeros((2 * nv, model.nu))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, step_a, step_b, None, None)
    # FD state order: (qpos tangent, qvel); ours: (arm, θ, arm vel, θ vel).
    order = [arm_v, pend_v, nv + arm_v, nv + pend_v]
    step_a, step_b = step_a[np.ix_(order, order)], step_b[order, :] * ARM_RANGE_RAD

    substeps = max(1, round(PENDULUM.control_period_s / timestep))
    late = min(substeps, round(design.latency_s / timestep))
    alpha = design.filter_alpha
    period_a = np.zeros((5, 5))
    period_b = np.zeros((5, 1))
    physics = np.eye(4)
    old_setpoint = np.zeros((4, 1))
    new_setpoint = np.zeros((4, 1))
    for index in range(substeps):
        physics = step_a @ physics
        old_setpoint = step_a @ old_setpoint
        new_setpoint = step_a @ new_setpoint
        if index < late:
            old_setpoint += step_b
        else:
            new_setpoint += step_b
    # new set point = (1 - α)·f + α·u
    period_a[:4, :4] = physics
    period_a[:4, SET_POINT : SET_POINT + 1] = old_setpoint + (1 - alpha) * new_setpoint
    period_a[SET_POINT, SET_POINT] = 1 - alpha
    period_b[:4] = alpha * new_setpoint
    period_b[SET_POINT] = alpha

    return PendulumModel(period_a, period_b)


def solve_riccati(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, iterations: int = 100_000
) -> np.ndarray:
    """P of the discrete algebraic Riccati equation, by value iteration (numpy only; these
    systems have five states, so it converges in a few hundred iterations)."""
    p = q.copy()
    for _ in range(iterations):
        gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        updated = q + a.T @ p @ (a - b @ gain)
        updated = (updated + updated.T) / 2
        if np.allclose(updated, p, rtol=1e-12, atol=1e-14):
            return updated
        p = updated
    raise ArithmeticError("the Riccati iteration did not converge (is the system stabilisable?)")


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """K of the discrete-time LQR u = −K x."""
    p = solve_riccati(a, b, q, r)
    gain: np.ndarray = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return gain


def kalman_gain(a: np.ndarray, c: np.ndarray, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Steady-state Kalman filter gain L of x̂ ← x̂ + L (y − C x̂) (the measurement update)."""
    p = solve_riccati(a.T, c.T, w, v)
    gain: np.ndarray = p @ c.T @ np.linalg.inv(c @ p @ c.T + v)
    return gain


class Balancer:
    """Balance near the upright: the LQR on :func:`linearise`'s period model, fed by a
    steady-state Kalman filter on the quantised angles the board reports.

    :meth:`start` when balance takes over, then each period :meth:`desired` (the LQR's
    action) and :meth:`applied` (the action the MCU was actually sent, which the estimate
    predicts with: a discrete action set may not reach the desired one)."""

    def __init__(self, design: SwingUpDesign, twin_model: mujoco.MjModel | None = None) -> None:
        self.model = linearise(design, twin_model)
        a, b = self.model.a, self.model.b
        self.gain = lqr_gain(a, b, np.diag(design.state_cost), np.eye(1) * design.action_cost)
        self._c = np.zeros((3, 5))
        self._c[0, ARM] = self._c[1, PENDULUM_ANGLE] = self._c[2, SET_POINT] = 1.0
        arm_step = 2 * ARM_RANGE_RAD / 4096
        encoder_step = 2 * math.pi / 1024
        measurement = np.diag([arm_step**2 * 4, encoder_step**2 / 3, 1e-10])
        process = np.diag([1e-7, 1e-7, 1e-3, 1e-3, 1e-10])
        self._kalman = kalman_gain(a, self._c, process, measurement)
        self._estimate: np.ndarray | None = None

    def start(self, observation: np.ndarray, theta: float, omega: float) -> None:
        """Balance takes over: the estimate starts from the observation (ω in rad/s)."""
        self._estimate = np.array(
            [observation[3], theta, observation[4], omega, observation[5]], dtype=float
        )

    def desired(self, observation: np.ndarray, theta: float) -> float:
        """The LQR's action for this period (the estimate takes in the observation)."""
        assert self._estimate is not None, "call start() first"
        measured = np.array([observation[3], theta, observation[5]], dtype=float)
        self._estimate = self._estimate + self._kalman @ (measured - self._c @ self._estimate)
        return float(np.clip(-(self.gain @ self._estimate)[0], -1.0, 1.0))

    def applied(self, action: float) -> None:
        """The action sent this period: the estimate is predicted through it."""
        assert self._estimate is not None, "call start() first"
        self._estimate = self.model.a @ self._estimate + self.model.b[:, 0] * action


class SwingUpController:
    """Swing-up by planning on the twin's model, balance by LQR with a Kalman filter.

    Use it as a policy: ``controller.reset()`` at each episode's start, then
    ``action = controller.act(observation)`` (an array of one value in [-1, 1]).
    """

    def __init__(self, design: SwingUpDesign | None = None) -> None:
        self.design = design or SwingUpDesign()
        self._balancer = Balancer(self.design)
        self.model, self.gain = self._balancer.model, self._balancer.gain
        self._planner = SwingUpPlanner(self.design)
        self._last_action = 0.0
        self.balancing = False

    def reset(self) -> None:
        """Start of an episode: forget the state estimate."""
        self._last_action = 0.0
        self.balancing = False
        self._planner.reset()

    def act(self, observation: np.ndarray) -> np.ndarray:
        theta = math.atan2(float(observation[1]), float(observation[0]))
        omega = float(observation[2]) * 2 * math.pi
        if self.balancing and abs(theta) > self.design.release_angle_rad:
            self.balancing = False
        elif not self.balancing and abs(theta) < self.design.capture_angle_rad:
            self.balancing = True
            self._balancer.start(observation, theta, omega)
        if self.balancing:
            action = self._balancer.desired(observation, theta)
            self._balancer.applied(action)
            self._planner.reset()
        else:
            action = self._swing(observation, theta, omega)
        self._last_action = action
        return np.array([action], dtype=np.float32)

    def _swing(self, observation: np.ndarray, theta: float, omega: float) -> float:
        state = self._planner.estimate(observation, theta, omega)
        return self._planner.plan(state, float(observation[5]))


class SwingUpPlanner:
    """Receding-horizon swing-up on the twin's own MuJoCo model.

    Each control period it rolls the model out (``mujoco.rollout``) from the estimated
    state under every plan of the form "hold one set point, then switch once to another"
    (``swing_levels`` × ``swing_levels`` × switch times), through the MCU's filter and the
    latency, and applies the first set point of the plan whose predicted cost, the reward's
    own θ² + 0.5·ω² summed over ``horizon_periods``, is least. Last period's best plan,
    shifted, competes too, so that the plan does not flip for nothing.

    The board reports velocities averaged over the last period (30 ms old on average);
    :meth:`estimate` corrects them by what the same model says the difference between the
    period's end and its average was, from last period's estimate and action.
    """

    def __init__(self, design: SwingUpDesign) -> None:
        self.design = design
        self.plant = MujocoPlant("pendulum")
        model = self.plant.model
        model.opt.timestep = design.planner_timestep_s
        self._substeps = max(1, round(PENDULUM.control_period_s / design.planner_timestep_s))
        self._late = min(self._substeps, round(design.latency_s / design.planner_timestep_s))
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._plans = self._candidate_plans()
        self._best: np.ndarray | None = None
        self._previous: tuple[np.ndarray, float, float] | None = None  # state, set point, action

    def _candidate_plans(self) -> np.ndarray:
        horizon, levels = self.design.horizon_periods, self.design.swing_levels
        plans = [
            [first] * switch + [second] * (horizon - switch)
            for first in levels
            for second in levels
            for switch in range(self.design.switch_every, horizon + 1, self.design.switch_every)
            if first != second or switch == horizon
        ]
        return np.array(plans, dtype=float)

    def reset(self) -> None:
        self._best = None
        self._previous = None

    def _controls(self, plans: np.ndarray, set_point: float) -> np.ndarray:
        """Per physics step servo targets (rad) of each plan: the old set point until the
        latency has passed, then the filtered new one, period by period."""
        count, horizon = plans.shape
        controls = np.empty((count, horizon * self._substeps, 1))
        filtered = np.full(count, set_point)
        alpha = self.design.filter_alpha
        for period in range(horizon):
            start = period * self._substeps
            controls[:, start : start + self._late, 0] = (filtered * ARM_RANGE_RAD)[:, None]
            filtered = filtered + alpha * (plans[:, period] - filtered)
            end = start + self._substeps
            controls[:, start + self._late : end, 0] = (filtered * ARM_RANGE_RAD)[:, None]
        return controls

    def _initial_state(self, state: np.ndarray) -> np.ndarray:
        data = self.plant.data
        mujoco.mj_resetData(self.plant.model, data)
        data.qpos[:2] = state[:2]
        data.qvel[:2] = state[2:4]
        initial = np.empty(mujoco.mj_stateSize(self.plant.model, self._spec))
        mujoco.mj_getState(self.plant.model, data, initial, self._spec)
        return initial

    def _roll(self, state: np.ndarray, set_point: float, plans: np.ndarray) -> np.ndarray:
        """Physics states (time, qpos, qvel) of every plan at every physics step."""
        initial = self._initial_state(state)
        controls = self._controls(plans, set_point)
        states, _ = rollout.rollout(self.plant.model, self.plant.data, initial[None, :], controls)
        result: np.ndarray = states
        return result

    def estimate(self, observation: np.ndarray, theta: float, omega: float) -> np.ndarray:
        """(arm, θ, arm velocity, dθ/dt) now, the reported average velocities corrected by
        the model's end-minus-average over the last period."""
        measured = np.array([observation[3], theta, observation[4], omega], dtype=float)
        if self._previous is None:
            return measured
        state, set_point, action = self._previous
        states = self._roll(state, set_point, np.array([[action]]))[0]
        end_velocity = states[-1, 3:5]
        average_velocity = (states[-1, 1:3] - state[:2]) / PENDULUM.control_period_s
        measured[2:] += end_velocity - average_velocity
        return measured

    def plan(self, state: np.ndarray, set_point: float) -> float:
        plans = self._plans
        if self._best is not None:
            shifted = np.append(self._best[1:], self._best[-1])
            plans = np.vstack([plans, shifted])
        states = self._roll(state, set_point, plans)
        ends = states[:, self._substeps - 1 :: self._substeps, :]
        theta = np.arctan2(np.sin(ends[:, :, 2]), np.cos(ends[:, :, 2]))
        omega_rev_s = ends[:, :, 4] / (2 * math.pi)
        cost = (theta**2 + 0.5 * omega_rev_s**2).sum(axis=1)
        best = int(np.argmin(cost))
        self._best = plans[best]
        action = float(plans[best, 0])
        self._previous = (state, set_point, action)
        return action
