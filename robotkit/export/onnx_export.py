"""Export a trained policy to one ONNX file that :mod:`robotkit.runtime` runs without torch.

The graph is the trainer's :class:`~robotkit.agents.policy.TorchPolicy` traced one step at a
time: observation normalisation, the frozen GRU encoder (or stack), the actor and the action
scale/bias, with the recurrent state as explicit inputs and ``next_*`` outputs, and for
discrete algorithms the argmax inside the graph. :mod:`robotkit.runtime.policy` documents
the inputs, outputs and metadata a file carries.

Why the legacy TorchScript exporter (``dynamo=False``): it turns ``nn.GRU`` into one ONNX
``GRU`` node per layer, which onnxruntime runs faster than any decomposition we measured
(``bench/inference.py`` times ``decompose_gru=True`` beside it), and it exports in a
fraction of a second, against seconds for the torch.export-based one.
"""

from __future__ import annotations

import copy
import io
import json
import logging
import tempfile
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import onnx
import torch
from torch import nn

from robotkit._version import __version__
from robotkit.atomic import atomic_write_bytes
from robotkit.export.gru import GRUStep
from robotkit.export.tidy import tidy
from robotkit.runtime.policy import (
    DIGEST_KEY,
    DIGEST_PLACEHOLDER,
    FORMAT_KEY,
    FORMAT_VERSION,
    PolicyInfo,
    open_session,
    seal_digest,
)

if TYPE_CHECKING:
    import onnxruntime as ort

OPSET = 17
"""ONNX opset of exported graphs (onnxruntime 1.17, the oldest we support, reads up to 20)."""

PARITY_TOLERANCE = 1e-4
"""Largest onnxruntime-vs-torch gap an export accepts, relative to the actions' scale (the
float32 rounding of a one-step graph stays near 1e-7; the tests hold exports to 1e-5)."""

QUANTIZATIONS = ("int8",)
"""Values of ``quantize``: onnxruntime dynamic quantisation of the weights to int8."""


class ExportError(ValueError):
    """The exported graph does not compute what the torch policy computes."""


class ExportablePolicy(Protocol):
    """What the exporter needs of a policy (``robotkit.agents.policy.TorchPolicy``)."""

    robot: str
    algo: str
    discrete: bool
    observation_dim: int
    action_dim: int
    state_names: tuple[str, ...]

    def initial_state(self, batch: int = 1) -> tuple[torch.Tensor, ...]: ...

    def metadata(self) -> dict[str, str]: ...

    def __call__(self, observation: torch.Tensor, *state: torch.Tensor) -> Any: ...


@dataclass(frozen=True)
class ActionError:
    """How far one policy's actions are from another's over the same observations."""

    steps: int
    """Steps compared (a whole episode, state carried)."""
    max_abs: float
    """Largest absolute difference of an action entry (discrete: of a Q-value)."""
    mean_abs: float
    """Mean absolute difference of an action entry (discrete: of a Q-value)."""
    differing_actions: int
    """Discrete policies: steps at which the chosen action differs (else 0)."""
    reference_max: float = 1.0
    """Largest absolute value the first policy produced (the scale of the errors)."""

    def describe(self) -> str:
        text = f"max |Δ| {self.max_abs:.3g}, mean |Δ| {self.mean_abs:.3g} over {self.steps} steps"
        if self.differing_actions:
            text += f", {self.differing_actions} different discrete actions"
        return text


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_policy` wrote and what it checked."""

    path: Path
    info: PolicyInfo
    size_bytes: int
    parity: ActionError
    """onnxruntime against the torch policy over one twin episode (Q-values if discrete)."""
    quantization_error: ActionError | None
    """int8 against float over the same episode, when quantised."""


# -- the graph -----------------------------------------------------------------------------


class _OneStep(nn.Module):
    """The policy as the graph computes it: discrete policies also emit the argmax."""

    def __init__(self, policy: nn.Module, discrete: bool) -> None:
        super().__init__()
        self.policy = policy
        self.discrete = discrete

    def forward(self, observation: torch.Tensor, *state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        action, *next_state = self.policy(observation, *state)
        if self.discrete:
            # ties go to the first index in both torch.argmax and ONNX ArgMax
            return (torch.argmax(action, dim=-1), action, *next_state)
        return (action, *next_state)


def _output_names(policy: ExportablePolicy) -> list[str]:
    head = ["action", "q_values"] if policy.discrete else ["action"]
    return [*head, *(f"next_{name}" for name in policy.state_names)]


def _batch_axes(policy: ExportablePolicy) -> dict[str, dict[int, str]]:
    axes: dict[str, dict[int, str]] = {"observation": {0: "batch"}, "action": {0: "batch"}}
    if policy.discrete:
        axes["q_values"] = {0: "batch"}
    for name in policy.state_names:
        axis = 1 if name == "hidden" else 0  # hidden is [layers, batch, width]
        axes[name] = {axis: "batch"}
        axes[f"next_{name}"] = {axis: "batch"}
    return axes


@contextmanager
def _quiet_torchscript_export() -> Iterator[None]:
    """Silence exactly the warnings the legacy exporter raises on a sound graph."""
    with warnings.catch_warnings():
        # chosen on purpose (see the module docstring); torch < 2.14 is pinned
        warnings.filterwarnings(
            "ignore", "You are using the legacy TorchScript-based ONNX export", DeprecationWarning
        )
        warnings.filterwarnings(
            "ignore", "The feature will be removed", DeprecationWarning, "torch.onnx"
        )
        # nn.GRU's input-size checks read shapes; they cannot change the traced graph
        warnings.filterwarnings(
            "ignore", "Converting a tensor to a Python boolean", torch.jit.TracerWarning
        )
        # about `sequence_lens`, which a one-step graph never has; batched parity is tested
        warnings.filterwarnings(
            "ignore", "Exporting a model to ONNX with a batch_size other than 1", UserWarning
        )
        yield


def _decomposed(policy: nn.Module) -> nn.Module:
    """A copy of ``policy`` whose GRUs are :class:`GRUStep` (MatMuls instead of ONNX GRU)."""
    policy = copy.deepcopy(policy)
    for name, module in list(policy.named_modules()):
        if isinstance(module, nn.GRU):
            parent_name, _, attribute = name.rpartition(".")
            parent = policy.get_submodule(parent_name) if parent_name else policy
            setattr(parent, attribute, GRUStep(module))
    return policy


def policy_metadata(
    policy: ExportablePolicy, source_run: str | None = None, quantization: str = "none"
) -> dict[str, str]:
    """The metadata properties of ``policy``'s graph: the policy's own, then robotkit's."""
    metadata = {key: str(value) for key, value in policy.metadata().items()}
    metadata.update(
        {
            FORMAT_KEY: FORMAT_VERSION,
            "robot": policy.robot,
            "algo": policy.algo,
            "action_kind": "discrete" if policy.discrete else "continuous",
            "observation_dim": str(policy.observation_dim),
            "action_dim": str(policy.action_dim),
            "state_names": json.dumps(list(policy.state_names)),
            "quantization": quantization,
            "robotkit_version": __version__,
            "source_run": source_run if source_run is not None else metadata.get("run_dir", ""),
        }
    )
    return metadata


def policy_graph(
    policy: ExportablePolicy,
    source_run: str | None = None,
    decompose_gru: bool = False,
    tidy_graph: bool = True,
) -> onnx.ModelProto:
    """``policy`` as one checked ONNX model with robotkit's metadata properties.

    ``tidy_graph=False`` keeps the graph exactly as ``torch.onnx.export`` wrote it (the
    bench's "plain export" baseline); :mod:`robotkit.export.tidy` says what tidying does.
    """
    module = policy if isinstance(policy, nn.Module) else None
    if module is None:
        raise TypeError(f"expected a torch.nn.Module policy, got {type(policy).__name__}")
    was_training = module.training
    module.eval()
    try:
        graph_module = _OneStep(_decomposed(module) if decompose_gru else module, policy.discrete)
        example = (torch.zeros(1, policy.observation_dim), *policy.initial_state(1))
        buffer = io.BytesIO()
        with torch.no_grad(), _quiet_torchscript_export():
            torch.onnx.export(
                graph_module,
                example,
                buffer,  # type: ignore[arg-type]  # the TorchScript exporter takes files
                input_names=["observation", *policy.state_names],
                output_names=_output_names(policy),
                dynamic_axes=_batch_axes(policy),
                opset_version=OPSET,
                do_constant_folding=True,
                dynamo=False,
            )
    finally:
        module.train(was_training)
    model = onnx.load_from_string(buffer.getvalue())
    if tidy_graph:
        model = tidy(model)
    model.producer_name = "robotkit"
    model.producer_version = __version__
    model.doc_string = (
        f"robotkit {policy.algo} policy for the {policy.robot}: one step per call, recurrent "
        "state as explicit inputs and next_* outputs (robotkit.runtime.OnnxPolicy runs it)"
    )
    set_metadata(model, policy_metadata(policy, source_run))
    onnx.checker.check_model(model, full_check=True)
    return model


def _sealed(data: bytes) -> bytes:
    """The serialised model ``data`` with the digest of its final bytes in its metadata
    (``robotkit.runtime.policy.DIGEST_KEY``), which every load of the file verifies."""
    model = onnx.load_from_string(data)
    metadata = {prop.key: prop.value for prop in model.metadata_props}
    set_metadata(model, {**metadata, DIGEST_KEY: DIGEST_PLACEHOLDER})
    return seal_digest(model.SerializeToString())


def set_metadata(model: onnx.ModelProto, metadata: Mapping[str, str]) -> None:
    """Replace ``model``'s metadata properties with ``metadata``."""
    del model.metadata_props[:]
    for key, value in sorted(metadata.items()):
        model.metadata_props.add(key=key, value=value)


# -- quantisation --------------------------------------------------------------------------


def _gemm_to_matmul(model: onnx.ModelProto) -> onnx.ModelProto:
    """Rewrite ``Gemm(A, W, b)`` with constant weights as ``MatMul`` + ``Add``: onnxruntime's
    dynamic quantisation only quantises MatMul."""
    model = copy.deepcopy(model)
    graph = model.graph
    initializers = {tensor.name: tensor for tensor in graph.initializer}
    nodes: list[onnx.NodeProto] = []
    for node in graph.node:
        attributes = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
        plain = attributes.get("alpha", 1.0) == 1.0 and attributes.get("beta", 1.0) == 1.0
        if (
            node.op_type != "Gemm"
            or not plain
            or attributes.get("transA", 0)
            or node.input[1] not in initializers
        ):
            nodes.append(node)
            continue
        weight = onnx.numpy_helper.to_array(initializers[node.input[1]])
        if attributes.get("transB", 0):
            weight = weight.T
        weight_name = f"{node.input[1]}_matmul"
        graph.initializer.append(
            onnx.numpy_helper.from_array(np.ascontiguousarray(weight), weight_name)
        )
        has_bias = len(node.input) > 2 and node.input[2]
        product = f"{node.output[0]}_product" if has_bias else node.output[0]
        nodes.append(onnx.helper.make_node("MatMul", [node.input[0], weight_name], [product]))
        if has_bias:
            nodes.append(onnx.helper.make_node("Add", [product, node.input[2]], [node.output[0]]))
    del graph.node[:]
    graph.node.extend(nodes)
    used = {name for node in graph.node for name in node.input}
    kept = [tensor for tensor in graph.initializer if tensor.name in used]
    del graph.initializer[:]
    graph.initializer.extend(kept)
    return model


class _DropMessage(logging.Filter):
    def __init__(self, prefix: str) -> None:
        super().__init__()
        self.prefix = prefix

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(self.prefix)


@contextmanager
def _without_preprocessing_advice() -> Iterator[None]:
    # onnxruntime logs this on the root logger for every model; its shape-inference
    # pre-pass adds nothing to graphs whose shapes the exporter already wrote
    message = _DropMessage("Please consider to run pre-processing before quantization")
    root = logging.getLogger()
    root.addFilter(message)
    try:
        yield
    finally:
        root.removeFilter(message)


def quantize_int8(model: onnx.ModelProto) -> onnx.ModelProto:
    """``model`` with its MatMul weights quantised to int8 (onnxruntime dynamic
    quantisation: activations are quantised on the fly, per tensor)."""
    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory() as directory, _without_preprocessing_advice():
        source, target = Path(directory, "float.onnx"), Path(directory, "int8.onnx")
        onnx.save(_gemm_to_matmul(model), source)
        quantize_dynamic(source, target, weight_type=QuantType.QInt8)
        quantized = onnx.load(target)
    metadata = {prop.key: prop.value for prop in model.metadata_props}
    set_metadata(quantized, {**metadata, "quantization": "int8"})
    quantized.producer_name, quantized.producer_version = "robotkit", __version__
    quantized.doc_string = model.doc_string
    onnx.checker.check_model(quantized, full_check=True)
    return quantized


# -- checking the file against torch -------------------------------------------------------


def _session_step(session: ort.InferenceSession, names: Sequence[str], discrete: bool) -> Any:
    """A closure stepping ``session`` with its state carried (plain ``run``, no runtime)."""
    state: dict[str, np.ndarray] = {}
    inputs = {value.name: value for value in session.get_inputs()}
    for name in names:
        shape = [dim if isinstance(dim, int) else 1 for dim in inputs[name].shape]
        state[name] = np.zeros(shape, np.float32)
    output_names = [output.name for output in session.get_outputs()]

    def step(observation: np.ndarray) -> tuple[Any, np.ndarray]:
        feeds = {"observation": observation.reshape(1, -1).astype(np.float32), **state}
        outputs = dict(zip(output_names, session.run(None, feeds), strict=True))
        for name in names:
            state[name] = outputs[f"next_{name}"]
        if discrete:
            return int(outputs["action"][0]), outputs["q_values"][0]
        return outputs["action"][0], outputs["action"][0]

    return step


@contextmanager
def _one_torch_thread() -> Iterator[None]:
    # one step of a small policy is ~100x slower on two contended threads than on one
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _torch_step(policy: ExportablePolicy) -> Any:
    state = list(policy.initial_state(1))

    def step(observation: np.ndarray) -> tuple[Any, np.ndarray]:
        with torch.no_grad(), _one_torch_thread():
            out, *next_state = policy(torch.from_numpy(observation.reshape(1, -1)), *state)
        state[:] = next_state
        values = out[0].numpy()
        return (int(values.argmax()) if policy.discrete else values), values

    return step


def episode_observations(
    robot: str, discrete: bool, act: Any, seed: int = 0, fallback_steps: int = 500
) -> np.ndarray:
    """The observations of one twin episode of ``robot`` driven by ``act``; random ones in
    the robot's bounds if its twin cannot be made here."""
    import gymnasium as gym

    from robotkit.envs import make_env

    try:
        env = make_env(robot, discrete)
    except (ValueError, ImportError, gym.error.Error):
        from robotkit.robots import get_robot

        spec = get_robot(robot)
        generator = np.random.default_rng(seed)
        return generator.uniform(
            spec.observation_low, spec.observation_high, (fallback_steps, spec.observation_dim)
        ).astype(np.float32)
    observations = []
    try:
        observation, _ = env.reset(seed=seed)
        done = False
        while not done:
            observations.append(observation)
            action, _ = act(observation)
            observation, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    finally:
        env.close()
    return np.stack(observations).astype(np.float32)


def compare(first: Any, second: Any, observations: np.ndarray, discrete: bool) -> ActionError:
    """Step both policies over ``observations`` (state carried) and measure the gap."""
    gaps, differing, largest = [], 0, 0.0
    for observation in observations:
        action_a, values_a = first(observation)
        action_b, values_b = second(observation)
        reference = np.asarray(values_a, np.float64)
        gaps.append(np.abs(reference - np.asarray(values_b, np.float64)))
        largest = max(largest, float(np.abs(reference).max()))
        differing += int(discrete and action_a != action_b)
    stacked = np.stack(gaps)
    return ActionError(
        len(observations), float(stacked.max()), float(stacked.mean()), differing, largest
    )


INT8_ACTION_TOLERANCE = 0.05
"""Largest |int8 − float| action entry (actions in [−1, 1]) an int8 export accepts without
``--force``: 5% of the range. Stand-in and trained policies measured 0.01-0.03
(docs/deployment.md); the 1.84 an issue saw meant actions of the opposite sign."""
INT8_DIFFERING_FRACTION = 0.05
"""Discrete policies: the largest fraction of steps whose int8 action may differ."""


def int8_problem(error: ActionError, discrete: bool) -> str | None:
    """Why ``error`` (int8 against float over an episode) is too large to use, or None."""
    if discrete:
        if error.differing_actions > INT8_DIFFERING_FRACTION * error.steps:
            return (
                f"int8 picks another action than float at {error.differing_actions} of "
                f"{error.steps} steps (more than {INT8_DIFFERING_FRACTION:.0%})"
            )
        return None
    if error.max_abs > INT8_ACTION_TOLERANCE * max(1.0, error.reference_max):
        return (
            f"int8 moves actions by up to {error.max_abs:.3g} against float (tolerance "
            f"{INT8_ACTION_TOLERANCE:g} of the [-1, 1] range)"
        )
    return None


# -- the entry points ----------------------------------------------------------------------


def export_policy(
    policy: ExportablePolicy,
    path: str | Path,
    quantize: str | None = None,
    source_run: str | None = None,
    decompose_gru: bool = False,
    seed: int = 0,
    force: bool = False,
) -> ExportResult:
    """Write ``policy`` to ``path`` as ONNX and check it against torch over one twin episode.

    ``quantize="int8"`` writes the int8 model instead and reports the action error it costs
    over the same episode; beyond :data:`INT8_ACTION_TOLERANCE` it raises
    :class:`ExportError` and writes nothing, unless ``force``. ``decompose_gru`` writes each
    GRU step as MatMuls (slower in onnxruntime, kept for comparison and for runtimes without
    the GRU operator).
    """
    if quantize is not None and quantize not in QUANTIZATIONS:
        raise ValueError(f"unknown quantisation {quantize!r}; choose one of {QUANTIZATIONS}")
    path = Path(path)
    model = policy_graph(policy, source_run, decompose_gru=decompose_gru or quantize == "int8")
    float_bytes = model.SerializeToString()
    with tempfile.TemporaryDirectory() as directory:
        float_path = Path(directory, "float.onnx")
        float_path.write_bytes(float_bytes)
        float_session = open_session(float_path)
        names = policy.state_names
        observations = episode_observations(
            policy.robot,
            policy.discrete,
            _session_step(float_session, names, policy.discrete),
            seed=seed,
        )
        parity = compare(
            _torch_step(policy),
            _session_step(float_session, names, policy.discrete),
            observations,
            policy.discrete,
        )
        if parity.max_abs > PARITY_TOLERANCE * max(1.0, parity.reference_max):
            raise ExportError(
                f"the exported graph disagrees with the torch policy ({parity.describe()}); "
                f"{path} was not written"
            )
        quantization_error = None
        data = float_bytes
        if quantize == "int8":
            data = quantize_int8(model).SerializeToString()
            int8_path = Path(directory, "int8.onnx")
            int8_path.write_bytes(data)
            quantization_error = compare(
                _session_step(float_session, names, policy.discrete),
                _session_step(open_session(int8_path), names, policy.discrete),
                observations,
                policy.discrete,
            )
            problem = int8_problem(quantization_error, policy.discrete)
            if problem is not None and not force:
                raise ExportError(f"{problem}; {path} was not written (--force writes it anyway)")
    atomic_write_bytes(path, _sealed(data))
    info = PolicyInfo.from_metadata(
        {prop.key: prop.value for prop in onnx.load(path, load_external_data=False).metadata_props},
        str(path),
    )
    return ExportResult(path, info, path.stat().st_size, parity, quantization_error)


def export_run(
    run_dir: str | Path,
    path: str | Path,
    checkpoint: str = "latest",
    quantize: str | None = None,
    force: bool = False,
) -> ExportResult:
    """Export the acting policy of the training run in ``run_dir`` (see :func:`export_policy`)."""
    from robotkit.train.rundir import load_policy

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run directory at {run_dir}")
    policy = load_policy(run_dir, checkpoint)
    return export_policy(
        policy, path, quantize=quantize, source_run=_source_name(run_dir, checkpoint), force=force
    )


def _source_name(run_dir: Path, checkpoint: str) -> str:
    """``<run name>/<checkpoint folder>``, with ``latest`` resolved where the run says."""
    try:
        from robotkit.train.rundir import RunDir

        folder = RunDir.open(run_dir).checkpoint_path(checkpoint).name
    except (ImportError, ValueError):
        folder = checkpoint
    return f"{run_dir.resolve().name}/{folder}"
