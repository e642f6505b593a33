"""``robotkit eval RUN_DIR``: a run's policy without exploration."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from robotkit.cli import main


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("eval") / "run"
    result = CliRunner().invoke(
        main,
        ["train", "pendulum", "--algo", "td3", "--steps", "300", "--warmup-steps", "100",
         "--eval-interval", "300", "--eval-episodes", "1", "--run-dir", str(path), "--quiet"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return path


def test_eval_prints_each_episode_and_the_mean(run_dir: Path) -> None:
    result = CliRunner().invoke(main, ["eval", str(run_dir), "--episodes", "2"])
    assert result.exit_code == 0, result.output
    returns = [float(x) for x in re.findall(r"episode \d: return\s+(-?[\d.]+)", result.output)]
    assert len(returns) == 2
    mean = float(re.search(r"mean return (-?[\d.]+)", result.output).group(1))  # type: ignore[union-attr]
    assert mean == pytest.approx(sum(returns) / 2, abs=0.1)


def test_eval_is_deterministic_for_a_seed(run_dir: Path) -> None:
    first = CliRunner().invoke(main, ["eval", str(run_dir), "--episodes", "1", "--seed", "3"])
    again = CliRunner().invoke(main, ["eval", str(run_dir), "--episodes", "1", "--seed", "3"])
    assert first.exit_code == 0 and first.output == again.output


def test_eval_of_a_directory_that_is_not_a_run_is_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["eval", str(tmp_path)])
    assert result.exit_code != 0
    assert "not a robotkit run directory" in result.output
    assert "Traceback" not in result.output


def test_eval_writes_a_video_of_the_first_episode(run_dir: Path, tmp_path: Path) -> None:
    video = tmp_path / "eval.gif"
    result = CliRunner().invoke(
        main, ["eval", str(run_dir), "--episodes", "1", "--video", str(video)]
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {video}" in result.output
    assert video.read_bytes()[:6] == b"GIF89a"


def test_eval_video_of_a_format_it_cannot_write_fails_before_the_episodes(
    run_dir: Path, tmp_path: Path
) -> None:
    result = CliRunner().invoke(main, ["eval", str(run_dir), "--video", str(tmp_path / "a.avi")])
    assert result.exit_code != 0 and "write .mp4, .gif, or .png" in result.output
    assert "episode 0" not in result.output


def mean_of(output: str) -> float:
    match = re.search(r"mean return (-?[\d.]+)", output)
    assert match, output
    return float(match.group(1))


def test_eval_on_several_devices_prints_a_row_per_device(run_dir: Path) -> None:
    runner = CliRunner()
    matrix = runner.invoke(
        main,
        ["eval", str(run_dir), "--episodes", "2", "--device", "twin", "--device", "twin://ideal"],
    )
    assert matrix.exit_code == 0, matrix.output
    rows = [line for line in matrix.output.splitlines() if line.startswith("| `")]
    assert [row.split("|")[1].strip() for row in rows] == ["`twin`", "`twin://ideal`"]
    for row, device in zip(rows, ("twin", "twin://ideal"), strict=True):
        alone = runner.invoke(main, ["eval", str(run_dir), "--episodes", "2", "--device", device])
        assert alone.exit_code == 0, alone.output
        mean = float(row.split("|")[2].split("±")[0].replace(",", ""))
        assert mean == pytest.approx(mean_of(alone.output), abs=0.05)
        assert re.fullmatch(r"[0-2]/2", row.split("|")[3].strip())


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--device", "twin", "--device", "twin://ideal", "--video", "a.mp4"], "one --device"),
        (["--device", "twin", "--device", "twin://nonsense"], "nonsense"),
    ],
)
def test_eval_on_several_devices_refuses_bad_input(
    run_dir: Path, extra: list[str], message: str
) -> None:
    result = CliRunner().invoke(main, ["eval", str(run_dir), "--episodes", "1", *extra])
    assert result.exit_code == 1
    assert len(result.output.strip().splitlines()) <= 2  # the first device's line, the error
    assert message in result.output


def test_run_on_several_devices_prints_a_row_per_device() -> None:
    result = CliRunner().invoke(
        main,
        ["run", "pendulum-r-td3", "--episodes", "1", "--seed", "100",
         "--device", "twin", "--device", "twin://ideal"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    rows = [line for line in result.output.splitlines() if line.startswith("| `")]
    assert len(rows) == 2 and "`twin://ideal`" in rows[1]
    episode_returns = re.findall(r"episode 0: return\s+(-?[\d.]+)", result.output)
    for row, episode_return in zip(rows, episode_returns, strict=True):
        assert float(row.split("|")[2].split("±")[0].replace(",", "")) == pytest.approx(
            float(episode_return),
            abs=0.056,  # the row rounds to 0.1, the episode to 0.01
        )
    refused = CliRunner().invoke(
        main, ["run", "pendulum-r-td3", "--on-board", "--device", "twin", "--device", "twin"]
    )
    assert refused.exit_code == 1 and "one --device" in refused.output


def test_upright_is_the_pendulum_up_and_none_for_the_quadruped() -> None:
    import numpy as np

    from robotkit.robots import get_robot

    pendulum = get_robot("pendulum")
    up = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32)  # cos θ 1: upright
    hanging = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32)
    assert pendulum.upright(up) is True and pendulum.upright(hanging) is False
    quadruped = get_robot("quadruped")
    assert quadruped.upright(np.zeros(quadruped.observation_dim, np.float32)) is None
