"""Run an exported robotkit policy with onnxruntime and numpy: no PyTorch anywhere.

An exported policy (``robotkit export``) is one ONNX graph, one step per call::

    observation [B, obs_dim] float32, <state inputs>  ->  action, <next state outputs>

with the recurrent state as explicit inputs and outputs named after the policy's
``state_names`` (``hidden`` ``[layers, B, width]``; ``previous_action`` ``[B, action_dim]``
for RA-; ``observation_stack`` for stack-) and ``next_<name>`` on the way out. Continuous
policies output ``action`` float32 ``[B, action_dim]`` in the robot's action units; discrete
ones output ``action`` int64 ``[B]`` (the argmax, inside the graph) and ``q_values``. The
model's metadata properties say which robot and algorithm it is (:data:`REQUIRED_KEYS`).

:class:`OnnxPolicy` keeps the state between calls and hands it back to the graph on the
next step. Speed matters (a robot's host runs it at control rate): the session runs on
one thread, inputs and outputs live in preallocated arrays bound once (two bindings whose
state buffers swap roles every step, so nothing is copied or allocated per step).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from robotkit.errors import first_line
from robotkit.targets import parse_task

FORMAT_KEY = "robotkit_format"
"""Metadata key that marks a graph as a robotkit policy; its value is the format version."""
FORMAT_VERSION = "1"
"""Version of the exported-policy layout (inputs, outputs, metadata) this runtime reads."""
REQUIRED_KEYS = (
    FORMAT_KEY,
    "robot",
    "algo",
    "action_kind",
    "observation_dim",
    "action_dim",
    "state_names",
)
"""Metadata every robotkit policy carries (besides layout, normalisation, hashes, versions)."""


class PolicyFileError(ValueError):
    """The file is not an ONNX model, or not a policy robotkit exported."""


class RobotMismatchError(ValueError):
    """The policy was exported for another robot than the one it is asked to drive."""


class ObservationError(ValueError):
    """An observation of the wrong shape, dtype or with non-finite values."""


DIGEST_KEY = "robotkit_sha256"
"""Metadata key whose value, ``sha256:<hex>``, is the SHA-256 of the whole file (weights,
graph and metadata) with that hex written as zeros: :func:`seal_digest` writes it at export,
:func:`check_digest` verifies it before a policy runs. Files exported before it existed
carry none and load unchecked."""

DIGEST_PLACEHOLDER = "sha256:" + "0" * 64
"""What an exporter sets ``DIGEST_KEY`` to before :func:`seal_digest`."""
# the metadata entry as protobuf writes it: field 1 (key) and field 2 (value), both
# length-delimited; 15 and 71 are the lengths of the key and of ``sha256:<64 hex>``
_DIGEST_ENTRY = re.compile(
    re.escape(b"\x0a\x0f" + DIGEST_KEY.encode() + b"\x12\x47sha256:") + rb"([0-9a-f]{64})"
)


def seal_digest(data: bytes) -> bytes:
    """``data`` (a serialised model whose metadata holds ``DIGEST_KEY`` set to
    ``DIGEST_PLACEHOLDER``) with the placeholder replaced by the file's digest."""
    entries = list(_DIGEST_ENTRY.finditer(data))
    if len(entries) != 1 or entries[0].group(1) != b"0" * 64:
        raise ValueError(f"the model does not hold exactly one {DIGEST_KEY} placeholder")
    digest = hashlib.sha256(data).hexdigest().encode()
    start, end = entries[0].span(1)
    return data[:start] + digest + data[end:]


def check_digest(path: Path, data: bytes) -> bool:
    """Whether the file's content (``data``, read from ``path``) carries a digest;
    :class:`PolicyFileError` naming the file if it does and the content does not match."""
    entries = list(_DIGEST_ENTRY.finditer(data))
    if not entries:
        if DIGEST_KEY.encode() in data:
            raise PolicyFileError(f"{path} is damaged: its {DIGEST_KEY} metadata is garbled")
        return False
    start, end = entries[-1].span(1)
    recorded = data[start:end].decode()
    if hashlib.sha256(data[:start] + b"0" * 64 + data[end:]).hexdigest() != recorded:
        raise PolicyFileError(
            f"{path} is damaged: its content does not match the SHA-256 in its metadata "
            "(changed or flipped bytes, e.g. in the weights); export it again"
        )
    return True


@dataclass(frozen=True)
class PolicyInfo:
    """What an exported policy's metadata says about it."""

    robot: str
    """Robot the policy was trained for (``pendulum``)."""
    algo: str
    """Training algorithm (``r-td3``)."""
    discrete: bool
    """True when the action is an index into the robot's discrete action table."""
    observation_dim: int
    """Length of one observation."""
    action_dim: int
    """Length of one continuous action, or the number of discrete actions."""
    state_names: tuple[str, ...]
    """Recurrent state carried between steps, in the graph's input order."""
    observation_layout: tuple[str, ...]
    """Name of each observation entry (empty if the file does not say)."""
    quantization: str
    """``none`` or ``int8``."""
    discrete_steps: tuple[float, ...] | None
    """Discrete policies: the command change of each action it was trained with; None when
    the file does not say (exported before robotkit recorded it) or the policy is
    continuous."""
    metadata: Mapping[str, str] = field(repr=False)
    """Every metadata property, as stored (normalisation, encoder hash, versions, run)."""

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, str], source: str) -> PolicyInfo:
        if FORMAT_KEY not in metadata:
            raise PolicyFileError(
                f"{source} is an ONNX model but not a robotkit policy (its metadata has no "
                f"{FORMAT_KEY!r}); export one with `robotkit export RUN_DIR -o policy.onnx`"
            )
        if metadata[FORMAT_KEY] != FORMAT_VERSION:
            raise PolicyFileError(
                f"{source} is a robotkit policy of format {metadata[FORMAT_KEY]}, this runtime "
                f"reads format {FORMAT_VERSION}; re-export it with this robotkit"
            )
        missing = [key for key in REQUIRED_KEYS if key not in metadata]
        if missing:
            raise PolicyFileError(f"{source}: robotkit metadata lacks {', '.join(missing)}")
        try:
            layout = tuple(json.loads(metadata.get("observation_layout", "[]")))
            steps = metadata.get("discrete_steps")
            return cls(
                robot=metadata["robot"],
                algo=metadata["algo"],
                discrete=metadata["action_kind"] == "discrete",
                observation_dim=int(metadata["observation_dim"]),
                action_dim=int(metadata["action_dim"]),
                state_names=tuple(json.loads(metadata["state_names"])),
                observation_layout=layout,
                quantization=metadata.get("quantization", "none"),
                discrete_steps=None if steps is None else tuple(map(float, json.loads(steps))),
                metadata=dict(metadata),
            )
        except (ValueError, TypeError) as error:
            raise PolicyFileError(f"{source}: unreadable robotkit metadata ({error})") from error

    @property
    def normalisation(self) -> dict[str, Any]:
        """Observation normalisation the graph applies (``{"mean": [...], "std": [...]}``)."""
        text = self.metadata.get("normalisation", "{}")
        value: dict[str, Any] = json.loads(text)
        return value


def session_options(threads: int = 1) -> ort.SessionOptions:
    """onnxruntime options for one small policy at control rate: one thread, sequential,
    every graph optimisation. More threads only add synchronisation to a 40 µs graph."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3  # errors only: the policy's own errors are raised
    return options


def open_session(path: str | Path, threads: int = 1) -> ort.InferenceSession:
    """An onnxruntime session on ``path``; :class:`PolicyFileError` if it is empty, not
    ONNX, or its content does not match the digest in its metadata (:data:`DIGEST_KEY`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no policy file at {path}")
    data = path.read_bytes()
    if not data:
        raise PolicyFileError(f"{path} is empty")
    check_digest(path, data)
    try:
        return ort.InferenceSession(
            data, session_options(threads), providers=["CPUExecutionProvider"]
        )
    except Exception as error:  # onnxruntime raises its own, unexported exception types
        raise PolicyFileError(
            f"{path} is not an ONNX model onnxruntime can load ({first_line(error)})"
        ) from error


def read_info(path: str | Path) -> PolicyInfo:
    """The metadata of the policy in ``path`` (loads the graph to read it)."""
    session = open_session(path)
    return PolicyInfo.from_metadata(session.get_modelmeta().custom_metadata_map, str(path))


_NUMPY_DTYPES = {"tensor(float)": np.float32, "tensor(int64)": np.int64}


def _concrete(shape: list[Any]) -> tuple[int, ...]:
    # the batch axis is symbolic in the file; one robot steps one observation at a time
    return tuple(dim if isinstance(dim, int) else 1 for dim in shape)


class OnnxPolicy:
    """An exported robotkit policy that acts one observation at a time.

    ``OnnxPolicy(path, robot="pendulum")`` loads ``path`` and checks that it is a robotkit
    policy for that robot (:class:`RobotMismatchError` otherwise). :meth:`act` takes one
    observation of shape ``(observation_dim,)`` (float32; other floats are converted) and returns
    the action: a float32 array of shape ``(action_dim,)``, or an ``int`` for a discrete
    policy. The recurrent state is kept between calls; :meth:`reset` zeroes it for a new
    episode (a fresh policy starts reset).
    """

    def __init__(self, path: str | Path, robot: str | None = None, threads: int = 1) -> None:
        self.path = Path(path)
        self.session = open_session(self.path, threads)
        meta = self.session.get_modelmeta().custom_metadata_map
        self.info = PolicyInfo.from_metadata(meta, str(self.path))
        if robot is not None:
            self.check_robot(robot)
        self._bind()

    # -- set-up --------------------------------------------------------------------------

    def check_robot(self, robot: str) -> None:
        """:class:`RobotMismatchError` unless this policy can drive ``robot``: exported for
        it, and for the observation layout its spec reports now."""
        if robot != self.info.robot:
            raise RobotMismatchError(
                f"{self.path.name} is a {self.info.robot} policy ({self.info.algo}); "
                f"it cannot drive the {robot}"
            )
        from robotkit.robots import get_robot

        fields = tuple(field.name for field in get_robot(robot).observation_fields)
        layout = self.info.observation_layout
        if (layout and layout != fields) or self.info.observation_dim != len(fields):
            raise RobotMismatchError(
                f"{self.path.name} reads observations ({', '.join(layout)}) but the {robot} "
                f"of this robotkit reports ({', '.join(fields)}); re-export it from a run "
                "made with this version"
            )
        if self.info.discrete and not parse_task(robot).is_gym:  # gym: the env's own indices
            self._check_discrete_steps(get_robot(robot).discrete_steps)

    def _check_discrete_steps(self, table: tuple[float, ...]) -> None:
        """:class:`RobotMismatchError` unless the policy's action indices mean the commands
        of the robot's discrete table now (a Q-network trained on other steps would be
        driven with these, silently)."""
        from robotkit.robots.base import format_steps

        steps = self.info.discrete_steps
        if steps is not None and np.allclose(steps, table, rtol=0.0, atol=1e-6):
            return
        current = format_steps(table)
        if steps is None:
            raise RobotMismatchError(
                f"{self.path.name} is a discrete policy that does not record its action table "
                f"(exported before robotkit recorded it; until protocol 3 the "
                f"{self.info.robot} stepped by +-0.2 / +-0.05, now {current}); train it again"
            )
        raise RobotMismatchError(
            f"{self.path.name} was trained on the discrete steps "
            f"{format_steps(steps)}, the {self.info.robot} of this "
            f"robotkit steps by {current}: train it again"
        )

    def _bind(self) -> None:
        inputs = {value.name: value for value in self.session.get_inputs()}
        outputs = {value.name: value for value in self.session.get_outputs()}
        names = self.info.state_names
        expected_inputs = ["observation", *names]
        expected_outputs = ["action", *(f"next_{name}" for name in names)]
        if self.info.discrete:
            expected_outputs.append("q_values")
        if sorted(inputs) != sorted(expected_inputs) or not set(expected_outputs) <= set(outputs):
            raise PolicyFileError(
                f"{self.path}: graph inputs {sorted(inputs)} / outputs {sorted(outputs)} do not "
                f"match its metadata (expected {expected_inputs} -> {expected_outputs})"
            )
        observation_shape = _concrete(inputs["observation"].shape)
        if observation_shape != (1, self.info.observation_dim):
            raise PolicyFileError(
                f"{self.path}: observation input has shape {inputs['observation'].shape}, "
                f"metadata says {self.info.observation_dim} entries"
            )
        self._observation = np.zeros(observation_shape, np.float32)
        self._observation_shape = observation_shape[1:]
        self._observation_view = memoryview(self._observation[0])
        action_out = outputs["action"]
        self._action = np.zeros(_concrete(action_out.shape), _NUMPY_DTYPES[action_out.type])
        self._action_row = self._action[0]  # a view for [1, A]; discrete reads self._action
        self._q_values = (
            np.zeros(_concrete(outputs["q_values"].shape), np.float32)
            if self.info.discrete
            else None
        )
        # Two buffers per state tensor: step k reads from one and writes the other.
        self._state = [
            tuple(np.zeros(_concrete(inputs[name].shape), np.float32) for _ in range(2))
            for name in names
        ]
        self._bindings = [self._make_binding(side) for side in (0, 1)]
        self._side = 0
        self._run_options = ort.RunOptions()
        # The public run_with_iobinding re-checks graph-capture settings on every call (a
        # few µs of Python); the wrapped C++ session is called directly when it exists.
        inner = getattr(self.session, "_sess", None)
        self._fast = [
            (inner, getattr(binding, "_iobinding", None)) if inner is not None else None
            for binding in self._bindings
        ]
        if any(fast is None or fast[1] is None for fast in self._fast):
            self._fast = [None, None]
        # One step at load: onnxruntime allocates on its first run (a robot's first step
        # should not pay for it), and the private fast path proves it still works here.
        try:
            self.act(self._observation[0].copy())
        except Exception:  # an onnxruntime whose internals differ: take the public path
            self._fast = [None, None]
            self.act(self._observation[0].copy())
        for buffers in self._state:
            for buffer in buffers:
                buffer.fill(0.0)
        self._side = 0

    def _make_binding(self, side: int) -> ort.IOBinding:
        binding = self.session.io_binding()

        def bind_input(name: str, array: np.ndarray) -> None:
            binding.bind_input(name, "cpu", 0, array.dtype, array.shape, array.ctypes.data)

        def bind_output(name: str, array: np.ndarray) -> None:
            binding.bind_output(name, "cpu", 0, array.dtype, array.shape, array.ctypes.data)

        bind_input("observation", self._observation)
        bind_output("action", self._action)
        if self._q_values is not None:
            bind_output("q_values", self._q_values)
        for name, buffers in zip(self.info.state_names, self._state, strict=True):
            bind_input(name, buffers[side])
            bind_output(f"next_{name}", buffers[1 - side])
        return binding

    # -- acting --------------------------------------------------------------------------

    def reset(self) -> None:
        """Zero the recurrent state: call it when a new episode starts."""
        for buffers in self._state:
            buffers[self._side].fill(0.0)

    def act(self, observation: np.ndarray) -> Any:
        """The action for ``observation``; advances the recurrent state by one step."""
        # Copying through a memoryview accepts exactly a float32 vector of the right length
        # (anything else raises and takes the checking path) and, like the NaN check on a
        # summed memoryview, costs a fraction of what numpy's machinery costs at this size.
        try:
            self._observation_view[:] = observation  # type: ignore[call-overload]
        except (TypeError, ValueError):
            self._observation[0] = self._checked(observation)
        if not math.isfinite(sum(self._observation_view)):
            self._check_finite()  # a NaN would poison the recurrent state for the episode
        fast = self._fast[self._side]
        if fast is not None:
            fast[0].run_with_iobinding(fast[1], self._run_options)
        else:
            self.session.run_with_iobinding(self._bindings[self._side], self._run_options)
        self._side = 1 - self._side
        if self._q_values is not None:
            return int(self._action[0])
        return self._action_row.copy()

    def _check_finite(self) -> None:
        values = self._observation[0]
        if not np.isfinite(values).all():
            raise ObservationError(f"observation must be finite, got {values}")
        # else finite values whose sum overflowed: absurd for a robot, but not an error

    def _checked(self, observation: Any) -> np.ndarray:
        """The slow path of :meth:`act`: a clear error, or the array to convert (another
        float dtype, a non-native byte order)."""
        expected = self._observation_shape
        if not isinstance(observation, np.ndarray):
            raise ObservationError(
                f"observation must be a numpy array of shape {expected}, got "
                f"{type(observation).__name__}"
            )
        if observation.shape != expected:
            layout = ", ".join(self.info.observation_layout)
            raise ObservationError(
                f"observation must have shape {expected} ({self.info.robot}: {layout}), "
                f"got shape {observation.shape}"
            )
        if observation.dtype.kind != "f":
            raise ObservationError(
                f"observation must be a float array (float32), got dtype {observation.dtype}"
            )
        return observation

    # -- inspection ----------------------------------------------------------------------

    @property
    def metadata(self) -> Mapping[str, str]:
        """Every metadata property of the file (robot, algo, layout, normalisation, ...)."""
        return self.info.metadata

    @property
    def state(self) -> dict[str, np.ndarray]:
        """A copy of the recurrent state the next :meth:`act` starts from."""
        return {
            name: buffers[self._side][...].copy()
            for name, buffers in zip(self.info.state_names, self._state, strict=True)
        }

    @property
    def q_values(self) -> np.ndarray | None:
        """The last step's Q-values (discrete policies), else None."""
        return None if self._q_values is None else self._q_values[0].copy()

    def __repr__(self) -> str:
        return f"OnnxPolicy({str(self.path)!r}, robot={self.info.robot!r}, algo={self.info.algo!r})"
