"""The quadruped twin and ``robotkit/Quadruped-v0``: standing, reward, falls, determinism."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robotkit  # noqa: F401 - registers the envs
from robotkit.devices.twin import TwinRealism
from robotkit.devices.twin.quadruped import QuadrupedTwin
from robotkit.mcu.core import SafetyFlag
from robotkit.paths import scene_path
from robotkit.robots.quadruped import QUADRUPED, REWARDS, SERVO_HOME_RAD, SERVO_NAMES

ENV_ID = "robotkit/Quadruped-v0"


def make(**options: Any) -> gym.Env:  # type: ignore[type-arg]
    return gym.make(ENV_ID, **options)


def twin_of(env: gym.Env) -> QuadrupedTwin:  # type: ignore[type-arg]
    twin = env.unwrapped.device  # type: ignore[attr-defined]
    assert isinstance(twin, QuadrupedTwin)
    return twin


def observation(yaw: float, pitch: float, roll: float, yaw_delta: float, d: float) -> np.ndarray:
    return np.array([*SERVO_HOME_RAD, yaw, pitch, roll, yaw_delta, d], dtype=np.float32)


def test_spec_matches_the_paper() -> None:
    assert QUADRUPED.action_dim == 8
    assert QUADRUPED.action_names == SERVO_NAMES
    assert QUADRUPED.observation_dim == 13
    names = [f.name for f in QUADRUPED.observation_fields[8:]]
    assert names == ["yaw", "pitch", "roll", "yaw_delta", "distance_delta"]
    assert QUADRUPED.control_period_s == 0.05
    assert QUADRUPED.max_episode_steps == 500


def test_standing_at_home_is_stable_for_a_whole_episode() -> None:
    env = make()
    twin = twin_of(env)
    env.reset(seed=0)
    terminated = truncated = False
    steps, heights, tilts = 0, [], []
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
        steps += 1
        _, pitch, roll = twin.orientation()
        heights.append(twin.torso_height())
        tilts.append(max(abs(pitch), abs(roll)))
    env.close()
    assert steps == QUADRUPED.max_episode_steps and truncated and not terminated
    assert min(heights) > 0.12 and max(heights) < 0.15
    assert max(tilts) < 0.02
    assert abs(info["episode_distance_m"]) < 0.01
    assert np.allclose(twin.servo_angles(), SERVO_HOME_RAD, atol=0.03)
    assert info["episode_safety_trips"] == 0


@pytest.mark.parametrize("name", sorted(REWARDS))
def test_reward_terms_at_known_states(name: str) -> None:
    from dataclasses import replace

    spec = replace(QUADRUPED, reward_name=name)
    level = spec.reward(observation(0.0, 0.0, 0.0, 0.0, 0.0), None)
    assert level.total == 0.0
    state = observation(yaw=0.2, pitch=-0.1, roll=0.3, yaw_delta=-0.05, d=0.01)
    reward = spec.reward(state, None)
    assert reward.total == pytest.approx(sum(reward.terms.values()))
    assert reward.terms["reward_forward"] == pytest.approx(1.0)  # 1 cm at weight 100
    if name == "paper":
        expected = {"turn": -0.05, "yaw": -0.02, "pitch": 0.01, "roll": -0.03}
    else:
        expected = {"turn": -0.005, "yaw": -0.02, "pitch": -0.01, "roll": -0.03}
    for term, value in expected.items():
        assert reward.terms[f"reward_{term}"] == pytest.approx(value, abs=1e-7)


def test_env_reward_choice_reaches_info_and_rejects_unknown_names() -> None:
    env = make(reward="paper", device="twin://ideal")
    env.reset(seed=1)
    obs, reward, _, _, info = env.step(np.full(8, 0.3, dtype=np.float32))
    terms = {k: v for k, v in info.items() if k.startswith("reward_")}
    assert set(terms) == {
        f"reward_{t}" for t in ("forward", "turn", "yaw", "pitch", "roll", "fall")
    }
    assert float(reward) == pytest.approx(sum(terms.values()))
    assert terms["reward_turn"] == pytest.approx(float(obs[11]))
    env.close()
    with pytest.raises(ValueError, match="unknown quadruped reward"):
        make(reward="fastest")


@pytest.mark.parametrize(("reward", "fall_term"), [("magnitude", -10.0), ("paper", 0.0)])
def test_falling_over_ends_the_episode_and_the_next_reset_stands_up(
    reward: str, fall_term: float
) -> None:
    env = make(reward=reward)
    twin = twin_of(env)
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.zeros(8, dtype=np.float32))
    assert info["reward_fall"] == 0.0
    data = twin.plant.data
    data.qpos[3:7] = [math.cos(0.6), math.sin(0.6), 0.0, 0.0]  # rolled 69° onto its side
    mujoco.mj_forward(twin.plant.model, data)
    _, reward_value, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
    assert terminated and not truncated
    assert "TILT" in info["safety"] and info["safety_trip"]
    assert info["reward_fall"] == fall_term
    terms = [v for k, v in info.items() if k.startswith("reward_")]
    assert float(reward_value) == pytest.approx(sum(terms))
    env.reset()
    assert not twin.fallen()
    assert twin.torso_height() > 0.12
    env.close()


def test_a_tilting_action_sequence_falls_and_terminates() -> None:
    env = make()
    env.reset(seed=0)
    # front legs swung back and folded, rear legs forward and straight, then the reverse,
    # every 0.5 s: the robot rocks until it dives over its front
    action = np.array([-1.0] * 4 + [1.0] * 4, dtype=np.float32)
    for step in range(1, 100):
        _, _, terminated, _, info = env.step(action if (step // 10) % 2 == 0 else -action)
        if terminated:
            break
    env.close()
    assert terminated, "the robot never fell"
    assert SafetyFlag.TILT.name in info["safety"]


def test_same_seed_same_trajectory() -> None:
    def run() -> tuple[np.ndarray, np.ndarray]:
        env = make()
        env.action_space.seed(7)
        observations, rewards = [env.reset(seed=7)[0]], []
        for _ in range(40):
            obs, reward, terminated, _, _ = env.step(env.action_space.sample())
            observations.append(obs)
            rewards.append(float(reward))
            if terminated:
                observations.append(env.reset()[0])
        env.close()
        return np.array(observations), np.array(rewards)

    first, second = run(), run()
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_passes_gymnasium_env_checker() -> None:
    env = make(render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    env.close()


def test_scene_steps_without_mujoco_warnings() -> None:
    model = mujoco.MjModel.from_xml_path(str(scene_path("quadruped")))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(0)
    low, high = model.actuator_ctrlrange.T
    for _ in range(100):
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data, nstep=10)
    raised = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(data.warning) if w.number}
    assert raised == {}
    assert abs(model.body_subtreemass[model.body("torso").id] - 1.0) < 0.05  # 1 kg class


def test_twin_episodes_raise_no_mujoco_warnings() -> None:
    env = make()
    env.reset(seed=3)
    for _ in range(150):
        _, _, terminated, _, _ = env.step(env.action_space.sample())
        if terminated:
            env.reset()
    assert twin_of(env).warnings() == {}
    env.close()


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(7, dtype=np.float32), "shape"),
        (np.zeros((1, 8), dtype=np.float32), "shape"),
        (np.array([np.nan] + [0.0] * 7, dtype=np.float32), "finite"),
    ],
)
def test_bad_actions_raise_a_clear_error(action: np.ndarray, message: str) -> None:
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    env.close()


def test_low_battery_makes_the_servos_limp_and_the_robot_sag() -> None:
    env = make(device="twin://ideal")
    twin = twin_of(env)
    env.reset(seed=0)
    twin.battery_voltage_v = 6.0
    for _ in range(20):
        _, _, _, _, info = env.step(np.zeros(8, dtype=np.float32))
    assert "LOW_BATTERY" in info["safety"]
    assert twin.torso_height() < 0.11  # nothing holds the legs up
    env.close()


def test_imu_drift_knob_turns_the_reported_yaw() -> None:
    realism = TwinRealism.ideal().with_changes(imu_drift_rad_s=0.02)
    env = make(realism=realism)
    env.reset(seed=0)
    for _ in range(100):  # 5 s standing still
        obs, *_ = env.step(np.zeros(8, dtype=np.float32))
    assert abs(float(obs[8])) == pytest.approx(0.1, abs=0.01)
    env.close()
    ideal = make(device="twin://ideal")
    ideal.reset(seed=0)
    for _ in range(100):
        obs, *_ = ideal.step(np.zeros(8, dtype=np.float32))
    assert abs(float(obs[8])) < 1e-3
    ideal.close()


def test_env_over_a_pty_matches_the_local_twin() -> None:
    from robotkit.devices.server import DeviceServer, ServerThread
    from robotkit.devices.transports.serial import PtyEndpoint
    from robotkit.devices.twin import make_twin

    endpoint = PtyEndpoint()
    twin = make_twin(QUADRUPED, "twin", discrete=False)
    server = DeviceServer(twin, endpoint.transport(), lockstep=True)
    with ServerThread(server):
        remote = make(device=f"serial://{endpoint.path}?period=0&timeout=2")
        local = make()
        try:
            np.testing.assert_array_equal(remote.reset(seed=4)[0], local.reset(seed=4)[0])
            rng = np.random.default_rng(0)
            for _ in range(10):
                action = rng.uniform(-0.5, 0.5, 8).astype(np.float32)
                obs_remote, reward_remote, *_ = remote.step(action)
                obs_local, reward_local, *_ = local.step(action)
                np.testing.assert_array_equal(obs_remote, obs_local)
                assert reward_remote == pytest.approx(reward_local)
        finally:
            remote.close()
            local.close()


def test_real_time_api_applies_on_arrival_and_samples_on_demand() -> None:
    twin = QuadrupedTwin(realism=TwinRealism.ideal())
    first = twin.reset(seed=0)
    twin.apply(np.full(8, 0.5, dtype=np.float32))
    start = twin.now_us()
    twin.advance(0.0125)  # 2.5 physics steps: 2 now, half a step owed
    twin.advance(0.0125)
    reading = twin.sample()
    assert twin.now_us() - start == 25_000
    assert reading.ack_seq == first.seq
    assert reading.observation[0] > first.observation[0]  # the hips started moving forward
    twin.close()
