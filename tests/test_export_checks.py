"""Exports that would mislead are refused unless forced: int8 weights that move the actions
beyond the stated tolerance, and a firmware blob whose ESP32-S2 estimate exceeds the
robot's control period."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from _policies import make_run_dir  # noqa: E402
from click.testing import CliRunner  # noqa: E402

from robotkit.cli import main  # noqa: E402
from robotkit.export.onnx_export import INT8_ACTION_TOLERANCE  # noqa: E402
from robotkit.train.rundir import RunDir  # noqa: E402


def invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, list(args))
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def coarse_int8_run(path: Path) -> Path:
    """A td3 run whose actor's last layer has one huge weight on a hidden unit that never
    fires: the float policy ignores it, but int8's per-row scale then rounds every other
    weight of the row to zero, so the int8 actions no longer follow the observations."""
    make_run_dir(path, "td3")
    run = RunDir.open(path)
    policy = run.load_policy()
    state = policy.state_dict()
    state["actor.net.2.bias"][0] = -1e4  # hidden unit 0 is dead after the ReLU
    state["actor.net.4.weight"] *= 30.0  # actions swing across [-1, 1]
    state["actor.net.4.weight"][0, 0] = 1e3
    policy.load_state_dict(state)
    run.save_checkpoint(2000, policy, {}, {"step": 2000}, lambda folder: folder.mkdir())
    return path


def test_the_default_policy_in_float32_is_too_slow_for_the_board(tmp_path: Path) -> None:
    make_run_dir(tmp_path / "run")  # r-td3, 3x128 GRU, 256-256: about 93 ms a step
    out = tmp_path / "board"
    code, output = invoke("export", str(tmp_path / "run"), "--target", "firmware", "-o", str(out))
    assert code == 1
    assert "the ESP32-S2 estimate, about 92.6 ms a step, exceeds the pendulum's 60 ms" in output
    assert "nothing written" in output and "--force" in output
    assert len(output.strip().splitlines()) == 1
    assert not out.exists()
    code, output = invoke(
        "export", str(tmp_path / "run"), "--target", "firmware", "-o", str(out), "--force"
    )
    assert code == 0, output
    assert "warning: the ESP32-S2 estimate" in output and "written because of --force" in output
    assert (out / "policy.rkp").is_file()


def test_int8_firmware_that_moves_actions_is_refused(tmp_path: Path) -> None:
    run = coarse_int8_run(tmp_path / "run")
    out = tmp_path / "board"
    args = ["export", str(run), "--target", "firmware", "-o", str(out), "--quantize", "int8"]
    code, output = invoke(*args)
    assert code == 1, output
    assert "int8 moves actions by up to" in output
    assert f"(tolerance {INT8_ACTION_TOLERANCE:g} of the [-1, 1] range)" in output
    assert not out.exists()
    code, output = invoke(*args, "--force")
    assert code == 0, output
    assert "int8 vs float32 on the board's runner: max |Δ|" in output
    assert json.loads((out / "policy.json").read_text())["weights"] == "int8"


def test_an_int8_board_policy_within_tolerance_is_written(tmp_path: Path) -> None:
    make_run_dir(tmp_path / "run", "td3")  # 256-256, no GRU: 1.3 ms in int8
    out = tmp_path / "board"
    code, output = invoke(
        "export", str(tmp_path / "run"), "--target", "firmware", "-o", str(out),
        "--quantize", "int8",
    )  # fmt: skip
    assert code == 0, output
    assert "warning" not in output
    assert "of the 60 ms control period" in output


def test_int8_onnx_that_moves_actions_is_refused(tmp_path: Path) -> None:
    run = coarse_int8_run(tmp_path / "run")
    out = tmp_path / "p.onnx"
    code, output = invoke("export", str(run), "-o", str(out), "--quantize", "int8")
    assert code == 1, output
    assert "int8 moves actions by up to" in output and f"{out} was not written" in output
    assert not out.exists()
    code, output = invoke("export", str(run), "-o", str(out), "--quantize", "int8", "--force")
    assert code == 0, output
    assert "warning: int8 moves actions" in output
    assert out.is_file()


def test_a_firmware_export_goes_again_into_its_existing_folder(tmp_path: Path) -> None:
    make_run_dir(tmp_path / "run", "td3")
    out = tmp_path / "board"
    args = ["export", str(tmp_path / "run"), "--target", "firmware", "-o", str(out)]
    for _ in range(2):  # the second time, -o is a folder that exists
        code, output = invoke(*args)
        assert code == 0, output
    assert sorted(p.name for p in out.iterdir()) == ["policy.json", "policy.rkp"]
    code, output = invoke("export", str(tmp_path / "run"), "-o", str(out))
    assert code == 2 and "-o names the .onnx file to write" in output
    code, output = invoke(*args[:-1], str(out / "policy.rkp"))
    assert code == 2 and "writes into a folder" in output
