"""ONNX export: the graph, its metadata, and parity with the torch policy over episodes."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import pytest
import torch
from _policies import make_policy, make_run_dir, stand_in
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.envs import env_id_for
from robotkit.export import ExportError, export_policy, export_run, policy_graph
from robotkit.runtime import OnnxPolicy, open_session

CONTINUOUS = ("td3", "r-td3", "ra-td3", "stack-td3", "sac", "ddpg")
DISCRETE = ("dqn", "r-dqn")


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """One step of a small net runs far slower on two contended threads than on one."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One exported file per algorithm (the export itself checks parity over an episode)."""
    directory = tmp_path_factory.mktemp("policies")
    files = {}
    for algo in CONTINUOUS + DISCRETE:
        result = export_policy(make_policy(algo), directory / f"{algo}.onnx")
        assert result.parity.steps == 500
        assert result.parity.max_abs <= 1e-5, (algo, result.parity)
        files[algo] = result.path
    return files


def _torch_episode_parity(
    algo: str, path: Path, seed: int = 3, robot: str = "pendulum"
) -> tuple[float, int, int]:
    """Drive the twin with the runtime for one whole episode while the torch policy steps
    beside it on the same observations, each carrying its own state. Returns the largest
    action (or Q-value) gap, the steps, and the number of different discrete actions."""
    policy = make_policy(algo, robot=robot)
    runtime = OnnxPolicy(path, robot=robot)
    env = gym.make(env_id_for(robot, policy.discrete))
    state = policy.initial_state(1)
    worst, steps, differing = 0.0, 0, 0
    try:
        observation, _ = env.reset(seed=seed)
        runtime.reset()
        done = False
        while not done:
            action = runtime.act(observation)
            with torch.no_grad():
                out, *state = policy(torch.from_numpy(observation[None]), *state)
            if policy.discrete:
                differing += int(action != int(out[0].argmax()))
                assert runtime.q_values is not None
                worst = max(worst, float(np.abs(runtime.q_values - out[0].numpy()).max()))
            else:
                worst = max(worst, float(np.abs(action - out[0].numpy()).max()))
            observation, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            steps += 1
    finally:
        env.close()
    return worst, steps, differing


@pytest.mark.parametrize("algo", CONTINUOUS + DISCRETE)
def test_runtime_matches_torch_over_a_whole_episode(algo: str, exported: dict[str, Path]) -> None:
    worst, steps, differing = _torch_episode_parity(algo, exported[algo])
    assert steps == 500
    assert worst <= 1e-5
    assert differing == 0


def test_quadruped_policy_matches_torch(tmp_path: Path) -> None:
    result = export_policy(make_policy("ra-td3", robot="quadruped"), tmp_path / "quadruped.onnx")
    assert (result.info.robot, result.info.action_dim) == ("quadruped", 8)
    assert result.parity.max_abs <= 1e-5
    worst, steps, _ = _torch_episode_parity("ra-td3", result.path, robot="quadruped")
    assert steps == 500 and worst <= 1e-5


def test_state_really_carries_the_history(exported: dict[str, Path]) -> None:
    """The same observation gives different actions after different histories, and
    ``reset`` brings back the first step's action: the state is carried, not re-zeroed."""
    policy = OnnxPolicy(exported["r-td3"])
    assert not policy.state["hidden"].any()
    observation = np.array([1.0, 0.0, 0.5, 0.2, -1.0, 0.3], np.float32)
    first = policy.act(observation)
    after_one = policy.state["hidden"]
    assert np.abs(after_one).max() > 0.01
    for _ in range(20):
        policy.act(np.array([-1.0, 0.0, 3.0, -1.0, 5.0, -0.8], np.float32))
    assert np.abs(policy.state["hidden"] - after_one).max() > 0.01
    later = policy.act(observation)
    assert np.abs(later - first).max() > 1e-6
    policy.reset()
    assert not policy.state["hidden"].any()
    np.testing.assert_array_equal(policy.act(observation), first)
    np.testing.assert_array_equal(policy.state["hidden"], after_one)


def test_ra_previous_action_is_the_policy_action_in_unit_range(exported: dict[str, Path]) -> None:
    policy = OnnxPolicy(exported["ra-td3"])
    assert policy.info.state_names == ("hidden", "previous_action")
    assert not policy.state["previous_action"].any()
    observation = np.zeros(6, np.float32)
    action = policy.act(observation)
    # the trainer's scale is 1 and bias 0, so the stored action equals the emitted one
    np.testing.assert_allclose(policy.state["previous_action"][0], action, atol=1e-7)
    policy.reset()
    assert not policy.state["previous_action"].any()
    assert not policy.state["hidden"].any()


def test_discrete_graph_holds_the_argmax(exported: dict[str, Path]) -> None:
    model = onnx.load(exported["r-dqn"])
    assert "ArgMax" in {node.op_type for node in model.graph.node}
    session = open_session(exported["r-dqn"])
    outputs = {value.name: value.type for value in session.get_outputs()}
    assert outputs["action"] == "tensor(int64)"
    policy = OnnxPolicy(exported["r-dqn"])
    action = policy.act(np.zeros(6, np.float32))
    assert isinstance(action, int)
    assert policy.q_values is not None
    assert action == int(np.argmax(policy.q_values))


@pytest.mark.parametrize("algo", ["r-td3", "ra-td3", "stack-td3", "r-dqn"])
def test_batched_graph_matches_torch(algo: str, exported: dict[str, Path]) -> None:
    policy = make_policy(algo)
    batch = 3
    generator = torch.Generator().manual_seed(1)
    observation = torch.rand(batch, 6, generator=generator) * 2 - 1
    state = tuple(torch.rand(t.shape, generator=generator) for t in policy.initial_state(batch))
    session = open_session(exported[algo])
    feeds = {"observation": observation.numpy()}
    feeds.update({name: t.numpy() for name, t in zip(policy.state_names, state, strict=True)})
    names = [output.name for output in session.get_outputs()]
    outputs = dict(zip(names, session.run(None, feeds), strict=True))
    with torch.no_grad():
        expected = policy(observation, *state)
    head = "q_values" if policy.discrete else "action"
    np.testing.assert_allclose(outputs[head], expected[0].numpy(), atol=1e-5)
    for name, tensor in zip(policy.state_names, expected[1:], strict=True):
        np.testing.assert_allclose(outputs[f"next_{name}"], tensor.numpy(), atol=1e-5)


def test_graph_is_one_checked_model_with_robotkit_metadata(exported: dict[str, Path]) -> None:
    model = onnx.load(exported["r-td3"])
    onnx.checker.check_model(model, full_check=True)
    ops = [node.op_type for node in model.graph.node]
    assert ops.count("GRU") == 3  # the encoder is in the graph, one node per layer
    assert [i.name for i in model.graph.input] == ["observation", "hidden"]
    assert [o.name for o in model.graph.output] == ["action", "next_hidden"]
    metadata = {prop.key: prop.value for prop in model.metadata_props}
    assert metadata["robot"] == "pendulum"
    assert metadata["algo"] == "r-td3"
    assert metadata["action_kind"] == "continuous"
    assert json.loads(metadata["state_names"]) == ["hidden"]
    assert metadata["robotkit_format"] == "1"
    assert metadata["robotkit_version"]
    assert metadata["encoder_hash"]
    assert "normalisation" in metadata and "observation_layout" in metadata
    assert "source_run" in metadata


@pytest.mark.parametrize("algo", ["r-td3", "ra-td3"])
def test_action_scale_and_bias_stay_in_the_graph(algo: str, tmp_path: Path) -> None:
    """A policy whose action scale and bias are not 1 and 0 (the contract's stand-in,
    built from plain torch modules) keeps them in the graph, and RA's previous action
    stays in policy units while the emitted action is scaled."""
    policy = stand_in(algo)
    result = export_policy(policy, tmp_path / f"{algo}.onnx")
    assert result.parity.max_abs <= 1e-5
    ops = [node.op_type for node in onnx.load(result.path).graph.node]
    assert "Mul" in ops and "Add" in ops
    runtime = OnnxPolicy(result.path)
    action = runtime.act(np.zeros(6, np.float32))
    if algo == "ra-td3":
        unit = runtime.state["previous_action"][0]
        np.testing.assert_allclose(action, unit * 0.9 + 0.05, atol=1e-6)


def test_decomposed_gru_matches_the_gru_operator(tmp_path: Path) -> None:
    policy = make_policy("ra-td3")
    result = export_policy(policy, tmp_path / "matmul.onnx", decompose_gru=True)
    assert result.parity.max_abs <= 1e-5
    ops = {node.op_type for node in onnx.load(result.path).graph.node}
    assert "GRU" not in ops and "MatMul" in ops


def test_int8_reports_the_action_error_it_costs(tmp_path: Path) -> None:
    result = export_policy(make_policy("r-td3"), tmp_path / "int8.onnx", quantize="int8")
    assert result.quantization_error is not None
    assert result.quantization_error.steps == 500
    assert 0 < result.quantization_error.max_abs < 0.1
    assert result.info.quantization == "int8"
    ops = {node.op_type for node in onnx.load(result.path).graph.node}
    assert ops & {"MatMulInteger", "DynamicQuantizeLinear"}
    OnnxPolicy(result.path, robot="pendulum").act(np.zeros(6, np.float32))


def test_an_export_that_disagrees_with_torch_is_not_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import robotkit.export.onnx_export as exporter

    def broken(model: onnx.ModelProto) -> onnx.ModelProto:
        for tensor in model.graph.initializer:  # corrupt the observation normalisation
            if tensor.name.endswith("obs_std"):
                tensor.CopyFrom(
                    onnx.numpy_helper.from_array(np.full(6, 3.0, np.float32), tensor.name)
                )
        return model

    monkeypatch.setattr(exporter, "tidy", broken)
    with pytest.raises(ExportError, match="disagrees with the torch policy"):
        export_policy(make_policy("td3"), tmp_path / "broken.onnx")
    assert not (tmp_path / "broken.onnx").exists()


def test_unknown_quantisation_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown quantisation"):
        export_policy(make_policy("td3"), tmp_path / "x.onnx", quantize="int4")


def test_policy_graph_needs_a_module() -> None:
    with pytest.raises(TypeError, match=r"torch\.nn\.Module"):
        policy_graph(object())  # type: ignore[arg-type]


def test_export_cli_writes_and_reports(tmp_path: Path) -> None:
    run_dir = make_run_dir(tmp_path / "run", "r-td3")
    output = tmp_path / "pendulum.onnx"
    result = CliRunner().invoke(main, ["export", str(run_dir), "-o", str(output)])
    assert result.exit_code == 0, result.output
    assert "r-td3 policy for the pendulum" in result.output
    assert "onnxruntime vs torch actions: max |Δ|" in result.output
    policy = OnnxPolicy(output, robot="pendulum")
    assert policy.metadata["source_run"] == "run/step_000001000"
    assert policy.metadata["run_dir"] == "run"


def test_export_run_matches_the_checkpoint(tmp_path: Path) -> None:
    run_dir = make_run_dir(tmp_path / "run", "dqn", seed=2)
    result = export_run(run_dir, tmp_path / "dqn.onnx")
    assert result.info.discrete and result.info.action_dim == 5
    assert result.parity.max_abs <= 1e-5


@pytest.mark.parametrize("recorded", ["unrecorded", [-0.2, -0.05, 0.0, 0.05, 0.2]])
def test_a_run_of_another_action_table_is_refused(tmp_path: Path, recorded: object) -> None:
    """A dqn run trained before the pendulum's table changed (or before runs recorded it):
    its Q-values index other commands. Export, eval and resume refuse it in one line and
    write nothing."""
    run_dir = make_run_dir(tmp_path / "run", "dqn", seed=2)
    config_path = run_dir / "config.json"
    stored = json.loads(config_path.read_text())
    assert stored["discrete_steps"] == [-0.5, -0.1, 0.0, 0.1, 0.5]  # recorded at training
    if recorded == "unrecorded":
        del stored["discrete_steps"]
    else:
        stored["discrete_steps"] = recorded
    config_path.write_text(json.dumps(stored))
    before = sorted(path.name for path in run_dir.rglob("*"))
    runner = CliRunner()
    output = tmp_path / "dqn.onnx"
    for command in (
        ["export", str(run_dir), "-o", str(output)],
        ["eval", str(run_dir), "--episodes", "1"],
        ["train", "pendulum", "--algo", "dqn", "--run-dir", str(run_dir), "--resume"],
    ):
        result = runner.invoke(main, command)
        assert result.exit_code != 0, command
        assert "train it again" in result.output, result.output
        assert "Traceback" not in result.output
        expected = "does not record" if recorded == "unrecorded" else "-0.2 -0.05 0 0.05 0.2"
        assert expected in result.output
    assert not output.exists()
    assert sorted(path.name for path in run_dir.rglob("*")) == before


def test_export_cli_errors_are_one_line(tmp_path: Path) -> None:
    runner = CliRunner()
    missing = runner.invoke(main, ["export", str(tmp_path / "nope"), "-o", "x.onnx"])
    assert missing.exit_code != 0
    assert "Error: no run directory" in missing.output
    (tmp_path / "empty").mkdir()
    not_a_run = runner.invoke(main, ["export", str(tmp_path / "empty"), "-o", "x.onnx"])
    assert not_a_run.exit_code != 0
    assert "not a robotkit run directory" in not_a_run.output
    assert "Traceback" not in not_a_run.output
