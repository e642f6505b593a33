"""robotkit.runtime and ``robotkit run``: clear errors, and no torch anywhere."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import onnx
import onnx.helper as oh
import pytest
from _policies import make_policy
from broker import Mosquitto
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.export import export_policy
from robotkit.runtime import (
    DIGEST_KEY,
    ObservationError,
    OnnxPolicy,
    PolicyFileError,
    RobotMismatchError,
    read_info,
)

REPO = Path(__file__).resolve().parents[1]

BLOCK_TORCH = textwrap.dedent(
    """
    import sys

    class NoTorch:
        # torch and onnx come with the training extra; the runtime must do without both
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "onnx"):
                raise ImportError(f"{name} is blocked in this test")
            return None

    sys.meta_path.insert(0, NoTorch())
    """
)


@pytest.fixture(scope="module")
def policies(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    directory = tmp_path_factory.mktemp("runtime")
    return {
        algo: export_policy(make_policy(algo), directory / f"{algo}.onnx").path
        for algo in ("r-td3", "r-dqn")
    }


@pytest.mark.parametrize("recorded", [None, [-0.2, -0.05, 0.0, 0.05, 0.2]])
def test_a_discrete_policy_of_another_action_table_is_refused(
    tmp_path: Path, recorded: list[float] | None
) -> None:
    """An r-dqn file that records no action table, or the pendulum's first one: its actions
    would mean other commands on this kit's pendulum, so driving it is refused."""
    policy = make_policy("r-dqn")
    metadata = policy.metadata()
    assert json.loads(metadata["discrete_steps"]) == [-0.5, -0.1, 0.0, 0.1, 0.5]
    if recorded is None:
        del metadata["discrete_steps"]
    else:
        metadata["discrete_steps"] = json.dumps(recorded)
    policy.metadata = lambda: metadata  # type: ignore[method-assign]
    path = export_policy(policy, tmp_path / "old.onnx").path
    assert OnnxPolicy(path).info.discrete_steps == (None if recorded is None else tuple(recorded))
    with pytest.raises(RobotMismatchError, match="train it again"):
        OnnxPolicy(path, robot="pendulum")
    result = CliRunner().invoke(main, ["run", str(path), "--episodes", "1"])
    assert result.exit_code != 0
    assert "train it again" in result.output
    assert "Traceback" not in result.output


def _without_torch(code: str) -> subprocess.CompletedProcess[str]:
    script = BLOCK_TORCH + textwrap.dedent(code)
    return subprocess.run(
        [sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_the_blocker_blocks() -> None:
    result = _without_torch("import torch\n")
    assert result.returncode != 0
    assert "torch is blocked in this test" in result.stderr


def test_runtime_and_run_work_where_torch_cannot_be_imported(policies: dict[str, Path]) -> None:
    result = _without_torch(
        f"""
        import numpy as np
        from robotkit.runtime import OnnxPolicy

        policy = OnnxPolicy({str(policies["r-td3"])!r}, robot="pendulum")
        action = policy.act(np.zeros(6, np.float32))
        assert action.shape == (1,) and action.dtype == np.float32

        from robotkit.cli import main
        for name in ("r-td3", "r-dqn"):
            path = {{"r-td3": {str(policies["r-td3"])!r}, "r-dqn": {str(policies["r-dqn"])!r}}}
            main(["run", path[name], "--episodes", "1"], standalone_mode=False)
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "onnx"))
        assert not loaded, loaded
        print("no torch")
        """
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("episode 0: return") == 2
    assert "no torch" in result.stdout


def test_run_prints_each_episode_return(policies: dict[str, Path]) -> None:
    result = CliRunner().invoke(main, ["run", str(policies["r-td3"]), "--episodes", "2"])
    assert result.exit_code == 0, result.output
    assert "r-td3 policy for the pendulum" in result.output
    assert "episode 0: return" in result.output and "episode 1: return" in result.output
    assert "steps 500" in result.output
    assert "mean return over 2 episodes" in result.output
    assert "policy step on this host: p50" in result.output


def test_same_seed_same_returns(policies: dict[str, Path]) -> None:
    runner = CliRunner()
    first = runner.invoke(main, ["run", str(policies["r-dqn"]), "--episodes", "1", "--seed", "4"])
    again = runner.invoke(main, ["run", str(policies["r-dqn"]), "--episodes", "1", "--seed", "4"])
    assert first.exit_code == 0, first.output
    episodes = [line for line in first.output.splitlines() if line.startswith("episode")]
    assert len(episodes) == 1
    assert episodes == [line for line in again.output.splitlines() if line.startswith("episode")]


# -- the errors a user meets -------------------------------------------------------------


def test_pendulum_policy_refuses_the_quadruped(policies: dict[str, Path]) -> None:
    with pytest.raises(
        RobotMismatchError, match=r"is a pendulum policy .*cannot drive the quadruped"
    ):
        OnnxPolicy(policies["r-td3"], robot="quadruped")
    result = CliRunner().invoke(main, ["run", str(policies["r-td3"]), "--robot", "quadruped"])
    assert result.exit_code != 0
    assert "cannot drive the quadruped" in result.output
    assert "Traceback" not in result.output
    rollout = CliRunner().invoke(main, ["rollout", "quadruped", "--policy", str(policies["r-td3"])])
    assert rollout.exit_code != 0
    assert "cannot drive the quadruped" in rollout.output


def without_digest(model: onnx.ModelProto) -> onnx.ModelProto:
    """``model`` as an older export (before the digest) or an edit that dropped it."""
    kept = [(p.key, p.value) for p in model.metadata_props if p.key != DIGEST_KEY]
    del model.metadata_props[:]
    for key, value in kept:
        model.metadata_props.add(key=key, value=value)
    return model


def test_a_policy_for_another_observation_layout(policies: dict[str, Path], tmp_path: Path) -> None:
    model = without_digest(onnx.load(policies["r-td3"]))
    for prop in model.metadata_props:
        if prop.key == "observation_layout":
            prop.value = prop.value.replace("arm_velocity", "arm_speed")
    path = tmp_path / "old.onnx"
    onnx.save(model, path)
    OnnxPolicy(path)  # without a robot to check against, the file itself is fine
    with pytest.raises(RobotMismatchError, match=r"arm_speed.*reports.*arm_velocity.*re-export"):
        OnnxPolicy(path, robot="pendulum")


def test_a_file_that_is_not_onnx(tmp_path: Path) -> None:
    path = tmp_path / "notes.onnx"
    path.write_text("these are not the weights you are looking for\n")
    with pytest.raises(PolicyFileError, match="is not an ONNX model"):
        OnnxPolicy(path)
    result = CliRunner().invoke(main, ["run", str(path)])
    assert result.exit_code != 0
    assert "is not an ONNX model" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no policy file"):
        OnnxPolicy(tmp_path / "absent.onnx")
    result = CliRunner().invoke(main, ["run", str(tmp_path / "absent.onnx")])
    assert result.exit_code != 0
    assert "no policy file" in result.output


def test_an_onnx_graph_without_robotkit_metadata(tmp_path: Path) -> None:
    x = oh.make_tensor_value_info("observation", onnx.TensorProto.FLOAT, [1, 6])
    y = oh.make_tensor_value_info("action", onnx.TensorProto.FLOAT, [1, 6])
    graph = oh.make_graph([oh.make_node("Relu", ["observation"], ["action"])], "plain", [x], [y])
    model = oh.make_model(graph, opset_imports=[oh.make_opsetid("", 17)])
    model.ir_version = 8
    path = tmp_path / "plain.onnx"
    onnx.save(model, path)
    with pytest.raises(PolicyFileError, match=r"not a robotkit policy.*robotkit export"):
        OnnxPolicy(path)
    result = CliRunner().invoke(main, ["run", str(path)])
    assert result.exit_code != 0
    assert "not a robotkit policy" in result.output


def test_a_policy_of_another_format_version(policies: dict[str, Path], tmp_path: Path) -> None:
    model = without_digest(onnx.load(policies["r-td3"]))
    for prop in model.metadata_props:
        if prop.key == "robotkit_format":
            prop.value = "99"
    path = tmp_path / "future.onnx"
    onnx.save(model, path)
    with pytest.raises(PolicyFileError, match=r"format 99.*re-export"):
        read_info(path)


@pytest.mark.parametrize(
    ("observation", "message"),
    [
        (np.zeros(8, np.float32), r"shape \(6,\) \(pendulum: pendulum_cos.*got shape \(8,\)"),
        (np.zeros((1, 6), np.float32), r"got shape \(1, 6\)"),
        (np.zeros(6, np.int64), "float array.*got dtype int64"),
        ([0.0] * 6, "numpy array of shape"),
        (np.array([0, 0, np.nan, 0, 0, 0], np.float32), "finite"),
    ],
)
def test_a_wrong_observation(policies: dict[str, Path], observation: object, message: str) -> None:
    policy = OnnxPolicy(policies["r-td3"])
    with pytest.raises(ObservationError, match=message):
        policy.act(observation)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "observation",
    [
        np.full(6, 0.25, np.float64),
        np.full(6, 0.25, np.dtype(">f4")),  # non-native byte order
        np.full(12, 0.25, np.float32)[::2],  # a strided view
        np.full((6, 1), 0.25, np.float32)[:, 0],
    ],
)
def test_other_float_observations_are_converted(
    policies: dict[str, Path], observation: np.ndarray
) -> None:
    policy = OnnxPolicy(policies["r-td3"])
    expected = policy.act(np.full(6, 0.25, np.float32))
    policy.reset()
    np.testing.assert_array_equal(policy.act(observation), expected)


def test_metadata_is_exposed(policies: dict[str, Path]) -> None:
    policy = OnnxPolicy(policies["r-dqn"])
    assert policy.info.robot == "pendulum" and policy.info.algo == "r-dqn"
    assert policy.info.discrete and policy.info.action_dim == 5
    assert policy.info.observation_layout[0] == "pendulum_cos"
    assert set(policy.info.normalisation) == {"mean", "std"}
    assert policy.metadata["encoder_hash"].startswith("sha256:")
    assert "r-dqn" in repr(policy)


def test_public_binding_path_gives_the_same_actions(policies: dict[str, Path]) -> None:
    """The runtime calls onnxruntime's wrapped session directly for speed; the public
    ``run_with_iobinding`` it falls back to computes the same steps."""
    fast, public = OnnxPolicy(policies["r-td3"]), OnnxPolicy(policies["r-td3"])
    public._fast = [None, None]
    generator = np.random.default_rng(0)
    for _ in range(5):
        observation = generator.uniform(-1, 1, 6).astype(np.float32)
        np.testing.assert_array_equal(fast.act(observation), public.act(observation))


@pytest.mark.broker
def test_run_drives_a_board_over_mqtt(policies: dict[str, Path], mosquitto: Mosquitto) -> None:
    """The hardware path: the twin served over a real broker stands in for the board."""
    from robotkit.devices.server import ServerThread, open_server

    server, _ = open_server("pendulum", mqtt_url=mosquitto.url(), lockstep=True)
    with ServerThread(server):
        url = mosquitto.url(query="period=0&timeout=5")
        arguments = ["run", str(policies["r-td3"]), "--device", url, "--episodes", "1"]
        result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 0, result.output
    assert f"on {url}" in result.output
    assert "episode 0: return" in result.output and "steps 500" in result.output


# -- the digest of an exported file ----------------------------------------------------------


def _weights_span(path: Path) -> tuple[int, int]:
    """Where the largest initializer's bytes lie in the file."""
    data = path.read_bytes()
    raw = max((t.raw_data for t in onnx.load(path).graph.initializer), key=len)
    start = data.find(raw)
    assert start > 0 and len(raw) > 2_000
    return start, start + len(raw)


def test_an_exported_policy_carries_the_digest_of_its_bytes(policies: dict[str, Path]) -> None:
    digest = OnnxPolicy(policies["r-td3"]).metadata[DIGEST_KEY]
    assert digest.startswith("sha256:") and len(digest) == 71 and digest != "sha256:" + "0" * 64


def test_flipped_bytes_in_the_weights_are_refused(
    policies: dict[str, Path], tmp_path: Path
) -> None:
    data = bytearray(policies["r-td3"].read_bytes())
    start, _ = _weights_span(policies["r-td3"])
    for at in range(start + 100, start + 670):  # ~570 bytes, as in the issue
        data[at] ^= 0x5A
    path = tmp_path / "flipped.onnx"
    path.write_bytes(bytes(data))
    with pytest.raises(PolicyFileError, match="does not match the SHA-256 in its metadata"):
        OnnxPolicy(path)
    with pytest.raises(PolicyFileError, match="does not match"):
        read_info(path)
    result = CliRunner().invoke(main, ["run", str(path), "--episodes", "1"])
    assert result.exit_code == 1
    assert f"{path} is damaged: its content does not match the SHA-256" in result.output
    assert len(result.output.strip().splitlines()) == 1


@pytest.mark.parametrize("cut", ["truncated", "empty"])
def test_a_cut_policy_file_is_one_line(policies: dict[str, Path], tmp_path: Path, cut: str) -> None:
    data = policies["r-td3"].read_bytes()
    path = tmp_path / f"{cut}.onnx"
    path.write_bytes(data[: len(data) // 2] if cut == "truncated" else b"")
    message = "is empty" if cut == "empty" else "is not an ONNX model|is damaged"
    with pytest.raises(PolicyFileError, match=message):
        OnnxPolicy(path)
    result = CliRunner().invoke(main, ["run", str(path), "--episodes", "1"])
    assert result.exit_code == 1
    assert len(result.output.strip().splitlines()) == 1, result.output


def test_a_policy_exported_before_the_digest_still_runs(
    policies: dict[str, Path], tmp_path: Path
) -> None:
    path = tmp_path / "older.onnx"
    onnx.save(without_digest(onnx.load(policies["r-td3"])), path)
    assert DIGEST_KEY not in OnnxPolicy(path, robot="pendulum").metadata
