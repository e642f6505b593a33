"""Device URLs and task names are parsed once, into typed values."""

from __future__ import annotations

from pathlib import Path

import pytest

from robotkit.targets import BoardURL, Task, TwinURL, is_twin, parse_device, parse_task

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("url", "name", "query"),
    [
        ("twin", "", ""),
        ("twin://ideal", "ideal", ""),
        ("twin://randomized", "randomized", ""),
        ("twin://hardware?calibration_seed=7", "hardware", "calibration_seed=7"),
        ("twin?encoder_counts=4096", "", "encoder_counts=4096"),
        ("twin:///abs/my-robot.toml", "/abs/my-robot.toml", ""),
        ("twin://my-robot.toml?servo_strength=0.3", "my-robot.toml", "servo_strength=0.3"),
    ],
)
def test_a_twin_url_is_its_preset_or_file_and_its_query(url: str, name: str, query: str) -> None:
    twin = parse_device(url)
    assert twin == TwinURL(url, name, query) and twin.is_twin and is_twin(url)
    assert twin.base == ("twin" if not name else f"twin://{name}")
    assert twin.realism_file == (name if name.endswith(".toml") else None)
    assert twin.randomized == (name == "randomized")


@pytest.mark.parametrize(
    ("url", "scheme"),
    [
        ("mqtt://127.0.0.1:1883/pendulum-01", "mqtt"),
        ("mqtts://alice:pw@broker:8883/pendulum-01?period=0.06", "mqtts"),
        ("serial:///dev/ttyACM0?baud=921600", "serial"),
    ],
)
def test_a_board_url_is_its_scheme(url: str, scheme: str) -> None:
    board = parse_device(url)
    assert board == BoardURL(url, scheme) and not board.is_twin and not is_twin(url)


@pytest.mark.parametrize("url", ["twins", "twin:ideal", "http://x", "", "/dev/ttyACM0", "mqtt"])
def test_anything_else_is_an_unknown_device(url: str) -> None:
    with pytest.raises(ValueError, match="unknown device"):
        parse_device(url)
    assert not is_twin(url)


def test_a_task_is_a_robot_or_a_gymnasium_env() -> None:
    assert parse_task("pendulum") == Task("pendulum") and not parse_task("pendulum").is_gym
    hopper = parse_task("gym:Hopper-v5")
    assert hopper == Task("gym:Hopper-v5", "Hopper-v5") and hopper.is_gym


def test_only_the_parser_reads_the_prefixes() -> None:
    """No layer re-parses a device or a task string with startswith."""
    found = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted((ROOT / "robotkit").rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if 'startswith("twin' in line or 'startswith("gym:' in line
    ]
    assert all(place.startswith("robotkit/targets.py:") for place in found), found
