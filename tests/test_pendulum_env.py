"""The pendulum envs: spaces, reward, episodes, seeding and bad input."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robotkit  # noqa: F401  (registers the envs)
from robotkit.devices.twin import TwinRealism
from robotkit.devices.twin.pendulum import PendulumTwin
from robotkit.paths import scene_path
from robotkit.robots.pendulum import PENDULUM

PENDULUM_IDS = ["robotkit/Pendulum-v0", "robotkit/PendulumDiscrete-v0"]


def upright_at_rest() -> np.ndarray:
    return np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)


@pytest.mark.parametrize("env_id", PENDULUM_IDS)
def test_env_passes_gymnasium_checker(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_reward_is_zero_upright_at_rest() -> None:
    assert PENDULUM.reward(upright_at_rest(), None).total == 0.0


def test_reward_terms_at_known_states() -> None:
    hanging = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)
    breakdown = PENDULUM.reward(hanging, None)
    assert breakdown.terms["reward_angle"] == pytest.approx(-(math.pi**2), rel=1e-6)
    assert breakdown.terms["reward_velocity"] == 0.0
    spinning = upright_at_rest()
    spinning[2] = 1.5  # rev/s
    assert PENDULUM.reward(spinning, None).total == pytest.approx(-0.5 * 1.5**2)
    quarter = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)
    assert PENDULUM.reward(quarter, None).total == pytest.approx(-((math.pi / 2) ** 2))


def test_step_reports_reward_terms_and_safety_in_info() -> None:
    env = gym.make("robotkit/Pendulum-v0")
    env.reset(seed=3)
    _, reward, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert reward == pytest.approx(info["reward_angle"] + info["reward_velocity"])
    for key in ("safety_flags", "safety", "safety_trip", "episode_safety_trips"):
        assert key in info
    env.close()


@pytest.mark.parametrize("env_id", PENDULUM_IDS)
def test_episode_truncates_at_500_steps(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
    assert (steps, terminated, truncated) == (500, False, True)
    env.close()


@pytest.mark.parametrize("env_id", PENDULUM_IDS)
def test_same_seed_gives_same_trajectory(env_id: str) -> None:
    def trajectory(seed: int) -> np.ndarray:
        env = gym.make(env_id)
        env.action_space.seed(7)
        rows = [env.reset(seed=seed)[0]]
        for _ in range(60):
            rows.append(env.step(env.action_space.sample())[0])
        env.close()
        return np.array(rows)

    first, again, other = trajectory(11), trajectory(11), trajectory(12)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_episodes_start_from_the_residual_swing() -> None:
    """Without a seed a reset continues from where the plant is; the 2 s servo stop leaves it
    swinging, so consecutive episodes start from different states."""
    env = gym.make("robotkit/Pendulum-v0")
    first, _ = env.reset(seed=5)
    for _ in range(100):
        env.step(np.array([0.8], dtype=np.float32))
    second, _ = env.reset()
    assert not np.allclose(first, second)
    env.close()


def test_reset_pause_lasts_two_simulated_seconds() -> None:
    twin = PendulumTwin()
    twin.reset(seed=0)
    started = twin.plant.data.time
    twin.reset()
    paused = twin.plant.data.time - started
    assert 2.0 - 1e-9 <= paused < 2.0 + PENDULUM.control_period_s
    twin.close()


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.array([np.nan], dtype=np.float32), "finite"),
        (np.array([0.1, 0.2], dtype=np.float32), "shape"),
        (np.zeros((1, 1), dtype=np.float32), "shape"),
    ],
)
def test_bad_continuous_action_gets_a_clear_error(action: np.ndarray, message: str) -> None:
    env = gym.make("robotkit/Pendulum-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    # the env is still usable: nothing already recorded is lost
    env.step(np.zeros(1, dtype=np.float32))
    env.close()


@pytest.mark.parametrize("action", [7, -1, 1.5, np.array([1, 2])])
def test_bad_discrete_action_gets_a_clear_error(action: object) -> None:
    env = gym.make("robotkit/PendulumDiscrete-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="discrete action"):
        env.step(action)
    env.close()


def test_step_before_reset_is_refused() -> None:
    env = gym.make("robotkit/Pendulum-v0", disable_env_checker=True)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(1, dtype=np.float32))
    env.close()


def test_unknown_device_gets_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown device"):
        gym.make("robotkit/Pendulum-v0", device="carrier-pigeon://x")


def test_scene_steps_without_mujoco_warnings() -> None:
    model = mujoco.MjModel.from_xml_path(str(scene_path("pendulum")))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(0)
    for _ in range(200):
        data.ctrl[:] = rng.uniform(*model.actuator_ctrlrange[0])
        mujoco.mj_step(model, data, nstep=12)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos))


def test_twin_episode_raises_no_mujoco_warning() -> None:
    env = gym.make("robotkit/Pendulum-v0")
    env.reset(seed=1)
    env.action_space.seed(1)
    for _ in range(500):
        env.step(env.action_space.sample())
    assert env.unwrapped.device.warnings() == {}
    env.close()


def test_observation_velocities_come_from_quantised_readings() -> None:
    """The twin reports derived velocities (encoder counts over time), not MuJoCo's."""
    twin = PendulumTwin(realism=TwinRealism(encoder_noise_counts=0.0, action_jitter_s=0.0))
    twin.reset(seed=2)
    reading = twin.step(np.zeros(1, dtype=np.float32))
    period = PENDULUM.control_period_s
    step_rev = reading.observation[2] * period * 1024  # counts moved in one period
    assert step_rev == pytest.approx(round(step_rev), abs=1e-3)
    assert reading.observation[2] != pytest.approx(twin.pendulum_velocity_rev_s(), abs=1e-6)
    twin.close()


def test_ideal_twin_tracks_true_state_closely() -> None:
    env = gym.make("robotkit/Pendulum-v0", device="twin://ideal")
    observation, _ = env.reset(seed=4)
    twin = env.unwrapped.device
    angle = math.atan2(observation[1], observation[0])
    assert angle == pytest.approx(twin.pendulum_angle(), abs=1e-5)
    env.close()


def test_render_returns_an_rgb_frame() -> None:
    env = gym.make("robotkit/Pendulum-v0", render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except mujoco.FatalError as error:  # pragma: no cover - machine without offscreen GL
        pytest.skip(f"no offscreen OpenGL here: {error}")
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a scene, not a blank image
    env.close()


def test_observation_table_matches_the_layout() -> None:
    table = PENDULUM.observation_table()
    for field in PENDULUM.observation_fields:
        assert f"`{field.name}`" in table
    assert PENDULUM.observation_dim == 6
    assert len(PENDULUM.discrete_actions) == 5
