"""Policies shipped with the kit: ``robotkit run NAME``, and what a broken one gets."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _policies import make_run_dir

from robotkit.runtime.shipped import (
    POLICIES_DIR,
    ShippedPolicyError,
    load_shipped,
    shipped_names,
)


@pytest.fixture(scope="module")
def shipped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A policies folder holding one policy shipped from an (untrained) run."""
    pytest.importorskip("torch")
    from robotkit.export.ship import ship_run

    base = tmp_path_factory.mktemp("shipped")
    run = make_run_dir(base / "run", algo="r-td3")
    (run / "metrics.csv").write_text("steps,eval_mean\n1000,-4900\n")
    ship_run(run, "pendulum-test", checkpoint="latest", directory=base / "policies")
    return base / "policies"


def test_a_shipped_policy_records_its_score_and_how_it_was_made(shipped: Path) -> None:
    policy = load_shipped("pendulum-test", shipped)
    assert shipped_names(shipped) == ["pendulum-test"]
    card = policy.card
    assert (card["robot"], card["algo"]) == ("pendulum", "r-td3")
    assert card["encoder_hash"].startswith("sha256:")
    score = card["score"]
    assert score["episodes"] == 10 and len(score["returns"]) == 10
    assert score["mean"] == pytest.approx(np.mean(score["returns"]), abs=0.01)
    assert card["trained_with"].startswith("robotkit train pendulum --algo r-td3")
    assert "pendulum-test: r-td3 for the pendulum, scored" in policy.summary()


def test_a_shipped_policy_is_scored_on_every_preset(shipped: Path) -> None:
    from robotkit.export.ship import SCORED_DEVICES

    policy = load_shipped("pendulum-test", shipped)
    presets = policy.preset_scores
    assert list(presets) == list(SCORED_DEVICES)
    assert presets["twin"] == policy.score
    for device, preset in presets.items():
        assert preset["device"] == device and len(preset["returns"]) == 10
    # the presets are other twins, not the plain one scored again
    assert presets["twin://hardware"]["returns"] != presets["twin"]["returns"]
    assert f"twin://hardware {presets['twin://hardware']['mean']:.1f}" in policy.summary()


def test_a_shipped_quadruped_policy_records_the_distance_of_each_episode(
    shipped: Path, tmp_path: Path
) -> None:
    pytest.importorskip("torch")
    from robotkit.export.ship import ship_run

    run = make_run_dir(tmp_path / "run", algo="td3", robot="quadruped")
    (run / "metrics.csv").write_text("steps,eval_mean\n1000,0\n")
    policy = ship_run(run, "quadruped-test", checkpoint="latest", directory=tmp_path / "out")
    hardware = policy.preset_scores["twin://hardware"]
    assert len(hardware["distances_m"]) == 10
    assert hardware["mean_distance_m"] == pytest.approx(np.mean(hardware["distances_m"]), abs=1e-3)
    assert f"({hardware['mean_distance_m']:.2f} m)" in policy.summary()
    assert "distances_m" not in load_shipped("pendulum-test", shipped).score  # no distance there


def test_the_training_command_names_a_device_and_a_seeded_replay() -> None:
    from robotkit.export.ship import trained_with

    config = {"robot": "pendulum", "algo": "r-td3", "seed": 3, "steps": 200000}
    plain = "robotkit train pendulum --algo r-td3 --seed 3 --steps 200000"
    assert trained_with({**config, "device": "twin", "seed_replay": "none"}) == plain
    assert trained_with(config) == plain  # a card written before these fields
    assert (
        trained_with({**config, "device": "twin://randomized", "seed_replay": "planner"})
        == plain + " --device twin://randomized --seed-replay planner"
    )


def copy_of(shipped: Path, tmp_path: Path) -> Path:
    target = tmp_path / "policies"
    shutil.copytree(shipped, target)
    return target


def test_a_missing_file_is_named(shipped: Path, tmp_path: Path) -> None:
    policies = copy_of(shipped, tmp_path)
    (policies / "pendulum-test" / "policy.onnx").unlink()
    with pytest.raises(ShippedPolicyError, match=r"incomplete: policy.onnx missing"):
        load_shipped("pendulum-test", policies)


def test_a_card_for_another_robot_is_stale(shipped: Path, tmp_path: Path) -> None:
    policies = copy_of(shipped, tmp_path)
    card_path = policies / "pendulum-test" / "card.json"
    card = json.loads(card_path.read_text())
    card["robot"], card["encoder_hash"] = "quadruped", "sha256:0"
    card_path.write_text(json.dumps(card))
    with pytest.raises(ShippedPolicyError, match="stale: robot 'quadruped' on the card"):
        load_shipped("pendulum-test", policies)


def test_an_unknown_name_lists_the_shipped_ones(shipped: Path) -> None:
    with pytest.raises(
        ShippedPolicyError, match=r"no shipped policy 'nope' \(shipped: pendulum-test\)"
    ):
        load_shipped("nope", shipped)


def test_robotkit_run_refuses_an_unknown_name() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "robotkit", "run", "pendulum-nonsense"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 1
    assert "is neither a policy file nor a shipped policy" in done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_names())
def test_every_shipped_policy_runs_without_torch_and_its_score_holds(name: str) -> None:
    """In a fresh interpreter where importing torch fails. The pendulum is chaotic: a policy
    that differs by float rounding (another CPU's kernels) scores differently episode by
    episode, so the mean must hold within three standard errors of the recorded one."""
    policy = load_shipped(name)
    score = policy.score
    # the scoring that made the card (robotkit.rollout.score_policy), where torch is absent
    script = (
        "import sys, json; sys.modules['torch'] = None\n"
        "from robotkit.rollout import score_policy\n"
        "from robotkit.runtime import load_shipped\n"
        f"shipped = load_shipped({name!r})\n"
        f"print(json.dumps(score_policy(shipped.onnx_path, {score['seed']}, "
        f"episodes={score['episodes']})))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr
    returns = json.loads(done.stdout)
    standard_error = score["std"] / math.sqrt(score["episodes"])
    assert np.mean(returns) >= score["mean"] - 3 * standard_error, (returns, score)
    assert (POLICIES_DIR / name / "metrics.csv").is_file()


def test_a_truncated_card_or_flipped_policy_is_named(shipped: Path, tmp_path: Path) -> None:
    policies = copy_of(shipped, tmp_path)
    card_path = policies / "pendulum-test" / "card.json"
    text = card_path.read_text()
    card_path.write_text(text[: len(text) // 2])
    with pytest.raises(ShippedPolicyError, match=r"card\.json is (damaged or )?cut short"):
        load_shipped("pendulum-test", policies)
    card_path.write_text(text)
    onnx_path = policies / "pendulum-test" / "policy.onnx"
    data = bytearray(onnx_path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    onnx_path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match the SHA-256 in its metadata"):
        load_shipped("pendulum-test", policies)
