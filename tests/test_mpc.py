"""The pendulum's sampling planner: its model is the twin's, it warm-starts, it swings up."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

import robotkit.envs  # noqa: F401  (registers the env ids)
from robotkit.cli import main
from robotkit.control.mpc import (
    MpcController,
    MpcDesign,
    MpcPlanner,
    PlanStart,
    TwinModel,
    clairvoyant_start,
)
from robotkit.mcu.pendulum import PendulumMcu, PendulumMcuConfig
from robotkit.rollout import RolloutPolicy, run_rollout


def make_twin_env(device: str = "twin", discrete: bool = False) -> gym.Env:
    env_id = "robotkit/PendulumDiscrete-v0" if discrete else "robotkit/Pendulum-v0"
    env = gym.make(env_id, device=device)
    env.reset(seed=100)
    return env


def test_the_plan_predicts_the_twin_exactly_from_its_own_state() -> None:
    """Filter, latency, substeps and servo: a plan rolled out on the model is what the twin
    does under it (clairvoyant: the twin's state and the latencies it will draw)."""
    env = make_twin_env()
    twin = env.unwrapped.device  # type: ignore[attr-defined]
    design = MpcDesign(horizon_periods=8, planner_timestep_s=0.005)  # the twin's own step
    planner = MpcPlanner(design, TwinModel.from_twin(twin))
    start = clairvoyant_start(twin, 8, planner)
    plan = np.random.default_rng(0).uniform(-0.9, 0.9, (1, 8))
    rolled = planner.roll(plan, start)
    states = rolled.states
    pendulum = twin.plant.joint_qpos_address("pendulum")
    for period in range(8):
        twin.step(plan[0, period : period + 1])
        predicted = states[0, (period + 1) * planner.substeps - 1]
        assert predicted[1 + pendulum] == pytest.approx(twin.plant.data.qpos[pendulum], abs=1e-9)
    assert rolled.trips[0] == 0
    env.close()


def test_the_clairvoyant_plan_predicts_the_hardware_preset_exactly() -> None:
    """On ``twin://hardware`` too: the episode's sagging servo, the deadband and the
    log-normal latencies are what the clairvoyant planner rolls out."""
    env = gym.make("robotkit/Pendulum-v0", device="twin://hardware")
    twin = env.unwrapped.device  # type: ignore[attr-defined]
    planning_model = TwinModel.from_twin(twin)  # before the episode's sag is drawn
    observation, _ = env.reset(seed=100)
    assert twin.supply_factor < 1.0 and twin.realism.servo_deadband_rad > 0.0
    design = MpcDesign(horizon_periods=10, planner_timestep_s=0.005)
    controller = MpcController(planning_model, design, clairvoyant_twin=twin)
    controller.reset()
    start = controller._start(observation, 0.0, 0.0)
    planner = controller.planner
    np.testing.assert_array_equal(
        planner.model.actuator_forcerange, twin.plant.model.actuator_forcerange
    )
    # small moves about a held target: the deadband holds some, the latencies vary
    plan = 0.3 + np.cumsum(np.random.default_rng(1).normal(0.0, 0.01, (1, 10)), axis=1)
    rolled = planner.roll(plan, start)
    pendulum = twin.plant.joint_qpos_address("pendulum")
    held = []
    for period in range(10):
        before = float(twin.plant.data.ctrl[0])
        twin.step(plan[0, period : period + 1])
        held.append(float(twin.plant.data.ctrl[0]) == before)
        predicted = rolled.states[0, (period + 1) * planner.substeps - 1]
        assert predicted[1 + pendulum] == pytest.approx(twin.plant.data.qpos[pendulum], abs=1e-9)
    assert any(held) and not all(held)
    env.close()


def test_the_clairvoyant_plan_predicts_the_randomized_twin_exactly() -> None:
    """On ``twin://randomized`` the episode's drawn dowel length and tip mass are in the
    copy the planner steps (the twin's geometry copies with it) and in the model it plans on."""
    env = gym.make("robotkit/Pendulum-v0", device="twin://randomized")
    twin = env.unwrapped.device  # type: ignore[attr-defined]
    planning_model = TwinModel.from_twin(twin)
    observation, _ = env.reset(seed=100)
    default_mass = planning_model.model.body("pendulum").mass[0]
    drawn_mass = twin.plant.model.body("pendulum").mass[0]
    assert drawn_mass != pytest.approx(default_mass, rel=1e-3)  # this episode drew another body
    design = MpcDesign(horizon_periods=8, planner_timestep_s=0.005)
    controller = MpcController(planning_model, design, clairvoyant_twin=twin)
    controller.reset()
    start = controller._start(observation, 0.0, 0.0)
    planner = controller.planner
    assert planner.model.body("pendulum").mass[0] == pytest.approx(drawn_mass, rel=1e-12)
    # the LQR that takes the catch is designed on the drawn pendulum, not the default one
    default_gain = MpcController(planning_model, design).balancer.gain
    assert controller.balancer is planner.balancer
    assert not np.allclose(controller.balancer.gain, default_gain, rtol=1e-3)
    plan = np.random.default_rng(2).uniform(-0.9, 0.9, (1, 8))
    rolled = planner.roll(plan, start)
    pendulum = twin.plant.joint_qpos_address("pendulum")
    for period in range(8):
        twin.step(plan[0, period : period + 1])
        predicted = rolled.states[0, (period + 1) * planner.substeps - 1]
        assert predicted[1 + pendulum] == pytest.approx(twin.plant.data.qpos[pendulum], abs=1e-9)
    assert twin.plant.model.body("pendulum").mass[0] == drawn_mass  # the copy left it alone
    env.close()


def test_discrete_plans_move_the_command_as_the_mcu_does() -> None:
    planner = MpcPlanner(MpcDesign(horizon_periods=12), TwinModel.from_twin(twin_of()), True)
    plan = np.array([[4, 3, 3, 2, 1, 0, 0, 3, 3, 2, 2, 2]], dtype=float)  # inside the limits
    start = PlanStart(np.zeros(2), np.zeros(2), set_point=0.0, raw_command=0.0)
    set_points, trips = planner.commands(plan, start)
    mcu = PendulumMcu()
    expected = [mcu.on_discrete_action(int(index), period) for period, index in enumerate(plan[0])]
    np.testing.assert_allclose(set_points[0], expected, atol=1e-12)
    assert trips[0] == 0
    # five "right fast" from 0.8 go past the soft limit: the plan is charged the trips
    over = PlanStart(np.zeros(2), np.zeros(2), set_point=0.8, raw_command=0.8)
    assert planner.commands(np.full((1, 5), 4.0), over)[1][0] > 0


def test_discrete_plans_take_the_table_the_twins_mcu_executes() -> None:
    steps = (-0.3, -0.02, 0.0, 0.02, 0.3)  # not the kit's: a table the host sent
    twin = twin_of()
    twin.mcu_config = dataclasses.replace(twin.mcu_config, command_deltas=steps)  # type: ignore[attr-defined]
    planner = MpcPlanner(MpcDesign(horizon_periods=4), TwinModel.from_twin(twin), True)
    start = PlanStart(np.zeros(2), np.zeros(2), set_point=0.0, raw_command=0.0)
    set_points, _ = planner.commands(np.array([[4.0, 4.0, 1.0, 2.0]]), start)
    mcu = PendulumMcu(PendulumMcuConfig(command_deltas=steps))
    expected = [mcu.on_discrete_action(index, period) for period, index in enumerate([4, 4, 1, 2])]
    np.testing.assert_allclose(set_points[0], expected, atol=1e-12)


def twin_of(device: str = "twin") -> object:
    from robotkit.devices import make_device
    from robotkit.robots.pendulum import PENDULUM

    return make_device(PENDULUM, device)


def test_plans_are_warm_started_from_the_last_one_shifted() -> None:
    planner = MpcPlanner(MpcDesign(horizon_periods=10, samples=16), TwinModel.from_twin(twin_of()))
    start = PlanStart(np.array([0.0, math.pi - 0.3]), np.zeros(2), 0.0, 0.0)
    best = planner.plan(start)
    assert planner.nominal is not None
    np.testing.assert_array_equal(planner.nominal, np.append(best.actions[1:], best.actions[-1]))
    # one period on, the shifted plan competes: the new best costs no more than it does
    end = best.states[planner.substeps - 1]
    moved = PlanStart(end[1:3].copy(), end[3:5].copy(), float(best.actions[0] * 0.5), 0.0)
    shifted = planner.nominal.copy()
    rolled = planner.roll(shifted[None, :], moved)
    assert planner.plan(moved).cost <= planner.cost(rolled, moved)[0] + 1e-9


def hanging_energy_gain(steps: int) -> float:
    """How far from hanging the pendulum swings in ``steps`` planned periods on the ideal
    twin, starting nearly at rest."""
    env = make_twin_env("twin://ideal")
    twin = env.unwrapped.device  # type: ignore[attr-defined]
    twin.plant.data.qpos[:] = (0.0, math.pi - 0.05)
    twin.plant.data.qvel[:] = 0.0
    observation, *_ = env.step(np.zeros(1, np.float32))
    controller = MpcController(TwinModel.from_twin(twin), MpcDesign(samples=32, iterations=1))
    controller.reset()
    farthest = 0.0
    for _ in range(steps):
        observation, *_ = env.step(controller.act(observation))
        theta = math.atan2(observation[1], observation[0])
        farthest = max(farthest, math.pi - abs(theta))
    env.close()
    return farthest


def test_a_short_planned_rollout_from_hanging_pumps_energy_in() -> None:
    assert hanging_energy_gain(12) > 0.6  # rad from hanging (measured 0.95); at rest: 0.05


@pytest.mark.slow
def test_it_swings_up_and_balances_on_the_default_twin() -> None:
    (result,) = run_rollout("pendulum", RolloutPolicy.parse("mpc"), episodes=1, seed=100)
    assert result.upright_from is not None and result.upright_from < 120, result  # measured 64
    assert result.episode_return > -400 and result.safety_trips == 0, result  # measured -237


def test_the_rollout_prints_the_table_and_the_planning_time() -> None:
    result = CliRunner().invoke(
        main, ["rollout", "pendulum", "--policy", "mpc", "--episodes", "2", "--steps", "3"]
    )
    assert result.exit_code == 0, result.output
    assert "upright from" in result.output and "mean return" in result.output
    assert "planning time per control step (6 planned steps): mean" in result.output
    assert "the 60 ms control period" in result.output


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["quadruped", "--policy", "mpc"], "the MPC plans for the pendulum's twin"),
        (["pendulum", "--policy", "mpc", "--model", "mqtt://h:1883/p"], "--model must be a twin"),
        (["pendulum", "--policy", "mpc", "--model", "twin://nonsense"], "unknown twin preset"),
        (["pendulum", "--policy", "swing-up", "--model", "twin"], "use --policy mpc"),
        (["pendulum", "--policy", "zero", "--clairvoyant"], "use --policy mpc"),
        (["pendulum", "--policy", "mpc", "--clairvoyant", "--model", "twin"], "drop --model"),
        (
            ["pendulum", "--policy", "nonsense"],
            "policy must be 'random', 'zero', 'swing-up', 'mpc'",
        ),
    ],
)
def test_bad_input_is_one_error_line(
    arguments: list[str], message: str, tmp_path: object, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # type: ignore[arg-type]
    result = CliRunner().invoke(main, ["rollout", *arguments, "--steps", "2"])
    assert result.exit_code == 1, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and message in lines[0], lines
    assert not list(tmp_path.iterdir())  # type: ignore[attr-defined]  # nothing written


def test_a_catch_is_scored_as_the_lqr_flies_it() -> None:
    """A plan reaching the catch is charged what the LQR makes of it from there: little
    from a gentle catch, a miss's cost from one it drops (moving away fast)."""
    planner = MpcPlanner(MpcDesign(catch_periods=10), TwinModel.from_twin(twin_of()))
    gentle = np.array([[0.0, 0.2, 0.0, -1.0, 0.0]])
    lost = np.array([[0.0, 0.29, 0.0, 8.0, 0.0]])
    assert planner.catch_cost(gentle)[0] < 2.0
    assert planner.catch_cost(lost)[0] > 50.0
    start = PlanStart(np.array([0.0, 0.2]), np.array([0.0, -1.0]), 0.0, 0.0)
    held = planner.roll(np.zeros((1, planner.design.horizon_periods)), start)
    physics = held.states[:1, 0]
    assert planner.fly_catch(physics, np.zeros(1))[0] < 2.0
    away = PlanStart(np.array([0.0, 0.29]), np.array([0.0, 8.0]), 0.0, 0.0)
    dropped = planner.roll(np.zeros((1, planner.design.horizon_periods)), away).states[:1, 0]
    assert planner.fly_catch(dropped, np.zeros(1))[0] > 100.0
