"""Domain randomisation: ``twin://randomized`` and a realism file's ``[randomize]`` table."""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robotkit.envs  # noqa: F401  (registers the env ids)
from robotkit.devices import make_device
from robotkit.devices.twin import TwinRealism, preset
from robotkit.devices.twin.pendulum import PendulumTwin
from robotkit.devices.twin.quadruped import QuadrupedTwin
from robotkit.devices.twin.randomize import RANDOMIZED_RANGES, RandomRange
from robotkit.paths import scene_path
from robotkit.robots import get_robot
from robotkit.robots.pendulum import ARM_RANGE_RAD

ENV_IDS = {"pendulum": "robotkit/Pendulum-v0", "quadruped": "robotkit/Quadruped-v0"}

# -- the plain twin and every existing preset stay as they were ----------------------------
GOLDEN_MUJOCO = ("4.1.0", "4.2.0")
GOLDEN = {
    ("robotkit/Pendulum-v0", "twin"): "2bb2153f1c038c3e",
    ("robotkit/Pendulum-v0", "twin://ideal"): "3afe1ea6ab8f3190",
    ("robotkit/Pendulum-v0", "twin://hardware"): "0ea920c8a74db0dc",
    ("robotkit/Pendulum-v0", "twin?calibration_seed=3"): "fa77be99b0f6c0b1",
    ("robotkit/PendulumDiscrete-v0", "twin"): "a60c62413f9ac3f8",
    ("robotkit/PendulumDiscrete-v0", "twin://ideal"): "8fcec73cb7e80026",
    ("robotkit/PendulumDiscrete-v0", "twin://hardware"): "2ad6604bfa6747c8",
    ("robotkit/Quadruped-v0", "twin"): "dabbaee5102129a0",
    ("robotkit/Quadruped-v0", "twin://ideal"): "9d6a55c8d29b2c40",
    ("robotkit/Quadruped-v0", "twin://hardware"): "198dad6439da182d",
    ("robotkit/Pendulum-v0", "pendulum.toml"): "bfd114cbe540f4fb",
    ("robotkit/Quadruped-v0", "quadruped.toml"): "c52bad5c93751737",
}
"""SHA-256 (first 16 hex digits) of the observations of 300 seeded steps, with an unseeded
reset half-way, recorded at c198c63, before the twin had randomisation (MuJoCo 4.1.0).
MuJoCo 4.2.0 gives the same digests, from that commit's tree and from main's (checked
22 December). The discrete env's were re-recorded at protocol version 3, whose action table
moves the command by ±0.5 / ±0.1 (±0.2 / ±0.05 before): with the old steps back they are
the digests of c198c63 again (checked 24 December)."""
GOLDEN_FILES = {
    "pendulum.toml": 'robot = "pendulum"\nbase = "hardware"\n\n[realism]\n'
    "servo_torque = [0.9]\npendulum_damping = 1.2\naction_latency_s = 0.012\n",
    "quadruped.toml": 'robot = "quadruped"\n\n[realism]\n'
    "servo_torque = [0.9, 1, 1, 1, 1, 1, 1, 0.8]\nimu_pitch_bias_rad = 0.01\n",
}


def _digest(env_id: str, device: str, steps: int = 300, seed: int = 7) -> str:
    env = gym.make(env_id, device=device)
    rng = np.random.default_rng(seed)
    digest = hashlib.sha256()
    observation, info = env.reset(seed=seed)
    assert "randomized" not in info
    digest.update(observation.tobytes())
    for k in range(steps):
        if k == steps // 2:
            observation, _ = env.reset()
            digest.update(observation.tobytes())
        if env_id.endswith("Discrete-v0"):
            action = rng.integers(0, 5)
        else:
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        observation, _, _, _, info = env.step(action)
        digest.update(observation.tobytes())
    assert "randomized" not in info
    env.close()
    return digest.hexdigest()[:16]


@pytest.mark.skipif(
    mujoco.__version__ not in GOLDEN_MUJOCO,
    reason=f"the observations are recorded for MuJoCo {', '.join(GOLDEN_MUJOCO)}",
)
@pytest.mark.parametrize(("env_id", "device"), list(GOLDEN))
def test_existing_presets_give_the_same_observations_as_before(
    env_id: str, device: str, tmp_path: Path
) -> None:
    if device in GOLDEN_FILES:
        (tmp_path / device).write_text(GOLDEN_FILES[device])
        url = f"twin://{tmp_path / device}"
    else:
        url = device
    assert _digest(env_id, url) == GOLDEN[env_id, device]


# -- draws ---------------------------------------------------------------------------------
def _episode_draws(robot: str, device: str, episodes: int, seed: int) -> list[dict[str, float]]:
    env = gym.make(ENV_IDS[robot], device=device)
    draws = []
    for episode in range(episodes):
        _, info = env.reset(seed=seed if episode == 0 else None)
        draws.append(info["randomized"])
    env.close()
    return draws


@pytest.mark.parametrize("robot", ["pendulum", "quadruped"])
def test_draws_differ_between_episodes_and_repeat_with_the_seed(robot: str) -> None:
    first = _episode_draws(robot, "twin://randomized", 3, seed=11)
    again = _episode_draws(robot, "twin://randomized", 3, seed=11)
    other = _episode_draws(robot, "twin://randomized", 1, seed=12)
    assert first == again
    for key in first[0]:
        assert len({episode[key] for episode in first}) == 3, key
        assert other[0][key] != first[0][key], key


def test_every_pendulum_draw_stays_within_its_range_and_reaches_the_model() -> None:
    twin = PendulumTwin(realism=TwinRealism.randomized("pendulum"))
    model = twin.plant.model
    ranges = RANDOMIZED_RANGES["pendulum"]
    pendulum = model.body("pendulum").id
    dof = twin._pendulum_v
    seen: dict[str, list[float]] = {key: [] for key in ranges}
    for episode in range(25):
        twin.reset(seed=4 if episode == 0 else None)
        draws = twin.randomized
        assert set(draws) == set(ranges)
        for key, value in draws.items():
            low, high = ranges[key]
            assert low <= value <= high, key
            seen[key].append(value)
        sag = twin.supply_factor  # the default twin has none
        assert sag == 1.0
        assert model.actuator_forcerange[0, 1] == pytest.approx(0.32 * draws["servo_torque"])
        assert model.actuator_gainprm[0, 0] == pytest.approx(2.0 * draws["servo_stiffness"])
        assert model.actuator_biasprm[0, 2] == pytest.approx(-0.2 * draws["servo_damping"])
        assert model.dof_damping[dof] == pytest.approx(0.0015 * draws["pendulum_damping"])
        length, tip = draws["pendulum_length"], draws["tip_mass"]
        assert model.body_mass[pendulum] == pytest.approx(0.015 + 0.011 * length + 0.009 * tip)
        assert model.geom_pos[model.geom("tip").id][2] == pytest.approx(0.3 * length)
        realism = twin.realism
        assert realism.action_latency_s == pytest.approx(0.010 * draws["action_latency_s"])
        assert realism.action_jitter_s == pytest.approx(0.005 * draws["action_jitter_s"])
        assert realism.encoder_noise_counts == pytest.approx(0.5 * draws["encoder_noise_counts"])
        assert realism.arm_noise_counts == pytest.approx(2.0 * draws["arm_noise_counts"])
    for key, values in seen.items():  # the draws cover their ranges, not one corner
        low, high = ranges[key]
        assert max(values) - min(values) > 0.5 * (high - low), key
    assert twin.warnings() == {}


def test_every_quadruped_draw_stays_within_its_range_and_reaches_the_model() -> None:
    twin = QuadrupedTwin(realism=TwinRealism.randomized("quadruped"))
    model = twin.plant.model
    nominal = mujoco.MjModel.from_xml_path(str(scene_path("quadruped")))
    ranges = RANDOMIZED_RANGES["quadruped"]
    foot = model.geom("front_left_foot_collision").id
    for episode in range(6):
        twin.reset(seed=9 if episode == 0 else None)
        draws = twin.randomized
        assert len(draws) == 8 + 9 + 3  # per servo, per body, friction and two biases
        for key, value in draws.items():
            low, high = ranges[key.split(".")[0]]
            assert low <= value <= high, key
        for index, servo in enumerate(get_robot("quadruped").action_names):
            torque = 0.92 * draws[f"servo_torque.{servo}"]
            assert model.actuator_forcerange[index, 1] == pytest.approx(torque)
        for body in ("torso", "rear_right_shank"):
            factor = draws[f"link_mass.{body}"]
            expected = nominal.body_mass[model.body(body).id] * factor
            assert model.body_mass[model.body(body).id] == pytest.approx(expected)
        assert model.geom_friction[foot, 0] == pytest.approx(draws["foot_friction"])
        assert twin.realism.imu_pitch_bias_rad == draws["imu_pitch_bias_rad"]
        assert twin.realism.imu_roll_bias_rad == draws["imu_roll_bias_rad"]
    assert twin.warnings() == {}


def test_the_draws_go_into_info_at_reset_and_on_every_step() -> None:
    env = gym.make("robotkit/Pendulum-v0", device="twin://randomized")
    _, info = env.reset(seed=2)
    at_reset = info["randomized"]
    for _ in range(3):
        info = env.step(env.action_space.sample())[4]
        assert info["randomized"] == at_reset
        assert info["randomized"] is not at_reset  # each step its own copy
    _, info = env.reset()
    assert info["randomized"] != at_reset
    env.close()


def test_a_run_on_a_randomized_twin_writes_each_episodes_draws(tmp_path: Path) -> None:
    """draws.csv: a row per training episode, the first the draws of a reset seeded with
    the run's seed; a resume drops the rows a cut-off session wrote past its checkpoint."""
    pytest.importorskip("torch")
    from click.testing import CliRunner

    from robotkit.cli import main
    from robotkit.train.rundir import RunDir

    def train(steps: int, *more: str) -> None:
        done = CliRunner().invoke(
            main,
            ["train", "pendulum", "--algo", "td3", "--steps", str(steps), "--seed", "3",
             "--warmup-steps", "100", "--batch-size", "32", "--hidden", "16,16",
             "--eval-interval", "1000", "--eval-episodes", "1", "--checkpoint-interval", "1000",
             "--device", "twin://randomized", "--run-dir", str(tmp_path / "run"), "--quiet",
             *more],
        )  # fmt: skip
        assert done.exit_code == 0, done.output

    train(1_000)
    run = RunDir.open(tmp_path / "run")
    rows = run.read_draws()
    assert [(row["steps"], row["episode"]) for row in rows] == [(500, 1), (1_000, 2)]
    env = gym.make("robotkit/Pendulum-v0", device="twin://randomized")
    first = env.reset(seed=3)[1]["randomized"]
    env.close()
    assert list(rows[0])[2:] == list(first)
    assert [rows[0][key] for key in first] == pytest.approx(list(first.values()), rel=1e-5)
    assert rows[0] != rows[1]
    with run.draws_path.open("a") as handle:  # a session cut off after its checkpoint
        handle.write("1200,3" + ",1" * len(first) + "\n")
    train(1_500, "--resume")
    steps = [row["steps"] for row in RunDir.open(tmp_path / "run").read_draws()]
    assert steps == [500, 1_000, 1_500]


@pytest.mark.parametrize("robot", ["pendulum", "quadruped"])
def test_the_randomized_env_passes_gymnasium_checker(robot: str) -> None:
    env = gym.make(ENV_IDS[robot], device="twin://randomized")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_a_files_ranges_apply_around_its_fitted_figures(tmp_path: Path) -> None:
    path = tmp_path / "unit.toml"
    path.write_text(
        'robot = "pendulum"\nbase = "randomized"\n\n[realism]\nservo_torque = [0.9]\n\n'
        "[randomize]\nservo_torque = [0.5, 0.6]\n"
    )
    twin = make_device(get_robot("pendulum"), f"twin://{path}")
    assert isinstance(twin, PendulumTwin)
    twin.reset(seed=0)
    torque = twin.randomized["servo_torque"]
    assert 0.5 <= torque <= 0.6  # the file's range in place of the preset's
    assert twin.plant.model.actuator_forcerange[0, 1] == pytest.approx(0.32 * 0.9 * torque)
    assert set(twin.randomized) == set(RANDOMIZED_RANGES["pendulum"])  # the rest: the base's


# -- the draws change the physics ---------------------------------------------------------
def _fixed(robot: str, tmp_path: Path, **values: float) -> str:
    """A realism file on ``twin://ideal`` whose ranges fix each key at its value."""
    lines = [f'robot = "{robot}"', 'base = "ideal"', "", "[randomize]"]
    lines += [f"{key} = [{value}, {value}]" for key, value in values.items()]
    path = tmp_path / f"{robot}-{'-'.join(f'{k}{v}' for k, v in values.items())}.toml"
    path.write_text("\n".join(lines) + "\n")
    return f"twin://{path}"


def _steps_to_set_point(url: str) -> int:
    """Control periods the arm takes to reach 90 % of a step to 0.6 from where it rests."""
    twin = make_device(get_robot("pendulum"), url)
    assert isinstance(twin, PendulumTwin)
    twin.reset(seed=0)
    target = 0.6 * ARM_RANGE_RAD
    for step in range(1, 60):
        twin.step(np.array([0.6], dtype=np.float32))
        if twin.arm_angle() >= 0.9 * target:
            return step
    raise AssertionError("the arm never reached its set point")


def test_a_weaker_servo_reaches_its_set_point_more_slowly(tmp_path: Path) -> None:
    nominal = _steps_to_set_point(_fixed("pendulum", tmp_path, servo_torque=1.0))
    weak = _steps_to_set_point(_fixed("pendulum", tmp_path, servo_torque=0.4))
    assert weak >= nominal + 2


def _swing_period_s(url: str) -> float:
    """The pendulum's free swing period, the arm held still: from its zero crossings."""
    twin = make_device(get_robot("pendulum"), url)
    assert isinstance(twin, PendulumTwin)
    observation = twin.reset(seed=0).observation
    data = twin.plant.data
    data.qpos[twin._pendulum_q] = math.pi + 0.3  # hanging, 0.3 rad out, at rest
    data.qvel[:] = 0.0
    hold = np.array([observation[5]], dtype=np.float32)  # the servo's command: it stays put
    period = get_robot("pendulum").control_period_s
    angles = []
    for _ in range(120):
        twin.step(hold)
        angles.append(math.remainder(twin.pendulum_angle() - math.pi, 2 * math.pi))
    swing = np.asarray(angles)
    k = np.nonzero(np.signbit(swing[1:]) != np.signbit(swing[:-1]))[0]
    crossings = (k + swing[k] / (swing[k] - swing[k + 1])) * period
    return float(2.0 * np.mean(np.diff(crossings)))


def test_a_longer_pendulum_swings_with_a_longer_period(tmp_path: Path) -> None:
    short = _swing_period_s(_fixed("pendulum", tmp_path, pendulum_length=0.9))
    long = _swing_period_s(_fixed("pendulum", tmp_path, pendulum_length=1.1))
    assert long > 1.05 * short
    heavy = _swing_period_s(_fixed("pendulum", tmp_path, tip_mass=1.3))
    light = _swing_period_s(_fixed("pendulum", tmp_path, tip_mass=0.7))
    assert heavy > light  # a heavier tip moves the centre of mass out


def test_heavier_links_sit_the_quadruped_lower(tmp_path: Path) -> None:
    heights = {}
    for factor in (0.9, 1.1):
        twin = make_device(get_robot("quadruped"), _fixed("quadruped", tmp_path, link_mass=factor))
        assert isinstance(twin, QuadrupedTwin)
        twin.reset(seed=0)
        heights[factor] = twin.torso_height()
        assert twin.warnings() == {}
    assert heights[1.1] < heights[0.9] - 2e-5  # the servos' stiffness gives under the load


def test_the_imu_bias_shows_in_the_pitch_the_robot_reads(tmp_path: Path) -> None:
    twin = make_device(
        get_robot("quadruped"), _fixed("quadruped", tmp_path, imu_pitch_bias_rad=0.03)
    )
    assert isinstance(twin, QuadrupedTwin)
    reading = twin.reset(seed=0)
    _, pitch, _ = twin.orientation()
    assert reading.observation[9] == pytest.approx(pitch + 0.03, abs=1e-5)


# -- bad input: one error naming the file and the key, nothing runs ------------------------
BAD_RANGES = {
    "low above high": ("pendulum", "servo_torque = [1.1, 0.8]", "randomize.servo_torque"),
    "negative mass": ("pendulum", "tip_mass = [-0.5, 1.0]", "randomize.tip_mass"),
    "zero mass": ("quadruped", "link_mass = [0, 1.1]", "randomize.link_mass"),
    "unknown key": ("pendulum", "servo_torqe = [0.8, 1.1]", "'servo_torqe'"),
    "the other robot's key": ("pendulum", "foot_friction = [0.7, 1.0]", "randomize.foot_friction"),
    "no pendulum IMU": ("pendulum", "imu_pitch_bias_rad = [-0.1, 0.1]", "imu_pitch_bias_rad"),
    "no quadruped pendulum": ("quadruped", "pendulum_length = [0.9, 1.1]", "pendulum_length"),
    "not a range": ("pendulum", "servo_torque = 0.8", "randomize.servo_torque"),
    "three numbers": ("pendulum", "servo_torque = [0.8, 0.9, 1.0]", "randomize.servo_torque"),
    "a factor of nothing": ("pendulum", "observation_delay_s = [0.5, 2]", "observation_delay_s"),
    "not numbers": ("quadruped", 'foot_friction = ["low", "high"]', "randomize.foot_friction"),
}


@pytest.mark.parametrize("case", list(BAD_RANGES))
def test_a_bad_range_is_one_error_naming_the_file_and_the_key(case: str, tmp_path: Path) -> None:
    robot, line, key = BAD_RANGES[case]
    path = tmp_path / "bad.toml"
    path.write_text(f'robot = "{robot}"\n\n[randomize]\n{line}\n')
    with pytest.raises(ValueError) as raised:
        gym.make(ENV_IDS[robot], device=f"twin://{path}")
    message = str(raised.value)
    assert str(path) in message and key in message
    assert "\n" not in message


def test_a_randomize_table_inside_realism_or_not_a_table_is_refused(tmp_path: Path) -> None:
    inside = tmp_path / "inside.toml"
    inside.write_text('robot = "pendulum"\n\n[realism]\nrandomize = [1, 2]\n')
    with pytest.raises(ValueError, match=r"inside\.toml: ranges go in their own table"):
        make_device(get_robot("pendulum"), f"twin://{inside}")
    scalar = tmp_path / "scalar.toml"
    scalar.write_text('robot = "pendulum"\nrandomize = 3\n')
    with pytest.raises(ValueError, match=r"scalar\.toml: randomize must be a table"):
        make_device(get_robot("pendulum"), f"twin://{scalar}")


def test_ranges_built_in_code_are_checked_too() -> None:
    with pytest.raises(ValueError, match=r"randomize\.servo_torque: low 2\.0 is above high 1\.0"):
        RandomRange("servo_torque", 2.0, 1.0)
    with pytest.raises(ValueError, match="the quadruped has no such field"):
        QuadrupedTwin(realism=TwinRealism.randomized("pendulum"))
    hardware = TwinRealism.hardware().with_changes(
        randomize=(RandomRange("action_jitter_s", 0.5, 2.0),)
    )
    with pytest.raises(ValueError, match="log-normal"):
        PendulumTwin(realism=hardware)
    with pytest.raises(ValueError, match="name the robot"):
        preset("randomized")
    with pytest.raises(ValueError, match="query cannot set them"):
        make_device(get_robot("pendulum"), "twin?randomize=1")
