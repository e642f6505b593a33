"""Export a trained policy for the board itself: a versioned binary blob that
``firmware/lib``'s ``PolicyRunner`` runs inside the MCU's control tick.

The blob holds what the ONNX file holds (observation normalisation, the frozen GRU, the
actor or Q-network, the action scale), as float32 or as int8 weights with a float32 scale
per output row, behind a 96-byte header with the robot, the algorithm, the encoder's hash
and two CRC-32s. Its layout is written out in ``firmware/lib/robotkit/src/robotkit/policy.h``
and ``docs/deployment.md``; this module and that header must agree (tests/test_policy_board.py
runs both on the same episodes).

    from robotkit.export.firmware import export_firmware_run
    result = export_firmware_run("runs/a", "board/", weights="int8")
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from robotkit.agents.encoder import GRUEncoder, IdentityEncoder
from robotkit.agents.networks import DeterministicActor, GaussianActor, QNetwork
from robotkit.agents.policy import TorchPolicy
from robotkit.atomic import atomic_write_bytes, atomic_write_text
from robotkit.export.onnx_export import ActionError, compare, episode_observations, int8_problem
from robotkit.protocol import RobotKind
from robotkit.runtime.board import (
    FLAG_PREVIOUS_ACTION,
    FORMAT_VERSION,
    HEADER_FORMAT,
    HEADER_SIZE,
    MAGIC,
    MAX_ACTIONS,
    MAX_GRU_LAYERS,
    MAX_GRU_WIDTH,
    MAX_LINEAR_LAYERS,
    MAX_OBSERVATION,
    MAX_WIDTH,
    OUTPUT_ACTIONS,
    OUTPUT_ARGMAX,
    WEIGHT_FORMATS,
    BoardPolicy,
)

BLOB_NAME = "policy.rkp"
CARD_NAME = "policy.json"


class FirmwareExportError(ValueError):
    """A policy the board's runner cannot run (its encoder, or a size beyond its limits)."""


@dataclass(frozen=True)
class FirmwarePolicy:
    """What ``export_firmware`` wrote, as ``policy.json`` records it."""

    robot: str
    algo: str
    weights: str
    encoder_hash: str
    observation_dim: int
    action_dim: int
    gru_width: int
    gru_layers: int
    widths: tuple[int, ...]
    blob_bytes: int
    weight_bytes: int
    macs_per_step: int
    payload_crc32: str
    source_run: str = ""


def linear_layers(policy: TorchPolicy) -> list[nn.Linear]:
    """The actor's (or Q-network's) linear layers in order; ReLU lies between each pair and
    a tanh (actions) or nothing (Q-values) after the last."""
    actor = policy.actor
    if isinstance(actor, DeterministicActor | QNetwork):
        layers = [m for m in actor.net if isinstance(m, nn.Linear)]
    elif isinstance(actor, GaussianActor):  # its deterministic mode: trunk, ReLU, mean
        layers = [*(m for m in actor.trunk if isinstance(m, nn.Linear)), actor.mean]
    else:
        raise FirmwareExportError(f"no board runner for a {type(actor).__name__}")
    if len(layers) > MAX_LINEAR_LAYERS:
        raise FirmwareExportError(
            f"{len(layers)} linear layers; the board runs at most {MAX_LINEAR_LAYERS}"
        )
    return layers


def quantise_rows(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric int8 per output row: (scale[rows] float32, values int8), with
    ``values * scale`` the nearest to ``weights``; an all-zero row gets scale 1."""
    largest = np.abs(weights).max(axis=1)
    scale = np.where(largest > 0, largest / 127.0, 1.0).astype(np.float32)
    values = np.clip(np.rint(weights / scale[:, None]), -127, 127).astype(np.int8)
    return scale, values


def _matrix_bytes(weights: np.ndarray, int8: bool) -> bytes:
    weights = np.ascontiguousarray(weights, dtype=np.float32)
    if not int8:
        return weights.astype("<f4").tobytes()
    scale, values = quantise_rows(weights)
    raw = values.tobytes()
    return scale.astype("<f4").tobytes() + raw + bytes(-len(raw) % 4)


def _floats(values: np.ndarray) -> bytes:
    return np.ascontiguousarray(values, dtype="<f4").tobytes()


def _check_limits(policy: TorchPolicy, widths: list[int], gru_width: int, layers: int) -> None:
    if policy.observation_dim > MAX_OBSERVATION or policy.action_dim > MAX_ACTIONS:
        raise FirmwareExportError("observation or action beyond the board runner's limits")
    if gru_width > MAX_GRU_WIDTH or layers > MAX_GRU_LAYERS:
        raise FirmwareExportError(
            f"a {layers}-layer GRU of width {gru_width}; the board runs at most "
            f"{MAX_GRU_LAYERS} layers of width {MAX_GRU_WIDTH}"
        )
    if max(widths) > MAX_WIDTH or policy.observation_dim + gru_width > MAX_WIDTH:
        raise FirmwareExportError(f"a layer wider than the board runner's {MAX_WIDTH}")


def _encoder(policy: TorchPolicy) -> tuple[nn.GRU | None, bool]:
    encoder = policy.encoder
    if isinstance(encoder, GRUEncoder):
        return encoder.gru, encoder.spec.with_action
    if isinstance(encoder, IdentityEncoder):
        return None, False
    raise FirmwareExportError(
        f"{policy.algo}: the board runs the GRU encoders (r-, ra-) and plain policies, not a "
        f"{type(encoder).__name__}"
    )


def _payload(policy: TorchPolicy, gru: nn.GRU | None, int8: bool) -> tuple[bytes, int, int]:
    """The payload, the bytes its weight matrices take, and multiply-accumulates a step."""
    parts = [_floats(policy.obs_mean.numpy()), _floats(policy.obs_std.numpy())]
    if not policy.discrete:
        parts += [_floats(policy.action_scale.numpy()), _floats(policy.action_bias.numpy())]
    weight_bytes, macs = 0, 0
    matrices: list[tuple[np.ndarray, np.ndarray | None]] = []
    if gru is not None:
        for layer in range(gru.num_layers):
            for kind in ("ih", "hh"):
                matrix = getattr(gru, f"weight_{kind}_l{layer}").detach().numpy()
                matrices.append((matrix, None))
    matrices += [
        (layer.weight.detach().numpy(), layer.bias.detach().numpy())
        for layer in linear_layers(policy)
    ]
    for matrix, bias in matrices:
        encoded = _matrix_bytes(matrix, int8)
        weight_bytes += len(encoded)
        macs += matrix.size
        parts.append(encoded)
        if bias is not None:
            parts.append(_floats(bias))
    return b"".join(parts), weight_bytes, macs


def _header(policy: TorchPolicy, shape: dict[str, int], payload: bytes, weights: str) -> bytes:
    widths = [layer.out_features for layer in linear_layers(policy)]
    hash_hex = policy.encoder_hash.removeprefix("sha256:")
    encoder_hash = bytes.fromhex(hash_hex)[:16] if hash_hex else bytes(16)
    algo = policy.algo.encode("ascii")
    if len(algo) > 16:
        raise FirmwareExportError(f"algorithm name {policy.algo!r} is longer than 16 bytes")
    fields = struct.pack(
        HEADER_FORMAT,
        MAGIC,
        FORMAT_VERSION,
        HEADER_SIZE,
        int(RobotKind[policy.robot.upper()]),
        OUTPUT_ARGMAX if policy.discrete else OUTPUT_ACTIONS,
        WEIGHT_FORMATS[weights],
        shape["flags"],
        policy.observation_dim,
        policy.action_dim,
        shape["gru_width"],
        shape["gru_layers"],
        len(widths),
        *(widths + [0] * (MAX_LINEAR_LAYERS - len(widths))),
        algo.ljust(16, b"\0"),
        encoder_hash.ljust(16, b"\0"),
        len(payload),
        zlib.crc32(payload),
    )
    assert len(fields) == HEADER_SIZE - 4
    return fields + struct.pack("<I", zlib.crc32(fields))


def firmware_blob(policy: TorchPolicy, weights: str = "float32") -> tuple[bytes, FirmwarePolicy]:
    """The blob of ``policy`` and its description; :class:`FirmwareExportError` if the
    board's runner cannot run it."""
    if weights not in WEIGHT_FORMATS:
        raise FirmwareExportError(f"weights must be one of {', '.join(WEIGHT_FORMATS)}")
    gru, with_action = _encoder(policy)
    gru_width = gru.hidden_size if gru is not None else 0
    gru_layers = gru.num_layers if gru is not None else 0
    widths = [layer.out_features for layer in linear_layers(policy)]
    _check_limits(policy, widths, gru_width, gru_layers)
    payload, weight_bytes, macs = _payload(policy, gru, weights == "int8")
    shape = {
        "flags": FLAG_PREVIOUS_ACTION if with_action else 0,
        "gru_width": gru_width,
        "gru_layers": gru_layers,
    }
    blob = _header(policy, shape, payload, weights) + payload
    card = FirmwarePolicy(
        robot=policy.robot,
        algo=policy.algo,
        weights=weights,
        encoder_hash=policy.encoder_hash,
        observation_dim=policy.observation_dim,
        action_dim=policy.action_dim,
        gru_width=gru_width,
        gru_layers=gru_layers,
        widths=tuple(widths),
        blob_bytes=len(blob),
        weight_bytes=weight_bytes,
        macs_per_step=macs,
        payload_crc32=f"{zlib.crc32(payload):08x}",
        source_run=policy.run_name,
    )
    return blob, card


def export_firmware(
    policy: TorchPolicy, directory: str | Path, weights: str = "float32", source_run: str = ""
) -> tuple[Path, FirmwarePolicy]:
    """Write ``policy.rkp`` (the blob) and ``policy.json`` (its description) into
    ``directory``, each atomically; returns the blob's path and the description."""
    blob, card = firmware_blob(policy, weights)
    if source_run:
        card = FirmwarePolicy(**{**asdict(card), "source_run": source_run})
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(folder / BLOB_NAME, blob)
    atomic_write_text(folder / CARD_NAME, json.dumps(asdict(card), indent=2) + "\n")
    return folder / BLOB_NAME, card


def export_firmware_run(
    run_dir: str | Path,
    directory: str | Path,
    checkpoint: str = "latest",
    weights: str = "float32",
    force: bool = False,
) -> FirmwareExport:
    """:func:`export_firmware` of the acting policy of the training run in ``run_dir``,
    checked first (:func:`check_firmware`): a blob whose int8 actions move beyond the
    tolerance, or whose ESP32-S2 estimate exceeds the robot's control period, raises
    :class:`FirmwareExportError` and writes nothing, unless ``force``."""
    from robotkit.train.rundir import load_policy

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run directory at {run_dir}")
    policy = load_policy(run_dir, checkpoint)
    blob, card = firmware_blob(policy, weights)
    float_blob = firmware_blob(policy, "float32")[0] if weights == "int8" else None
    check = check_firmware(blob, card, float_blob)
    if check.problems and not force:
        raise FirmwareExportError(
            f"{'; '.join(check.problems)}: nothing written to {directory} (--force writes "
            "it anyway)"
        )
    path, card = export_firmware(
        policy, directory, weights, source_run=f"{run_dir.name}/{checkpoint}"
    )
    return FirmwareExport(path, card, check)


@dataclass(frozen=True)
class FirmwareCheck:
    """What a blob was measured against before it is written."""

    estimate: StepEstimate
    control_period_ms: float
    """The robot's control period: the board steps the policy once per tick."""
    int8_error: ActionError | None
    """int8 against float32 weights over one twin episode, both in the board's arithmetic
    (:class:`robotkit.runtime.board.BoardPolicy`); None for float32 blobs."""
    problems: tuple[str, ...]
    """One line each: what exceeds its limit (empty: all within)."""


@dataclass(frozen=True)
class FirmwareExport:
    """What :func:`export_firmware_run` wrote and what it checked."""

    blob_path: Path
    card: FirmwarePolicy
    check: FirmwareCheck


def check_firmware(
    blob: bytes, card: FirmwarePolicy, float_blob: bytes | None = None, seed: int = 0
) -> FirmwareCheck:
    """Measure ``blob`` (described by ``card``) against the board's limits: the ESP32-S2
    step estimate against the robot's control period, and, for int8 weights, its actions
    against ``float_blob`` (the same policy with float32 weights) over one twin episode
    (:data:`robotkit.export.onnx_export.INT8_ACTION_TOLERANCE`)."""
    from robotkit.robots import get_robot

    estimate = esp32s2_step_estimate(card)
    period_ms = get_robot(card.robot).control_period_s * 1e3
    problems = []
    if estimate.total_ms > period_ms:
        problems.append(
            f"the ESP32-S2 estimate, about {estimate.total_ms:.1f} ms a step, exceeds the "
            f"{card.robot}'s {period_ms:.0f} ms control period"
        )
    int8_error = None
    if card.weights == "int8":
        if float_blob is None:
            raise ValueError("an int8 blob is checked against its float32 twin: pass float_blob")
        int8_error = _int8_error(blob, float_blob, card, seed)
        problem = int8_problem(int8_error, card.algo.endswith("dqn"))
        if problem is not None:
            problems.append(problem)
    return FirmwareCheck(estimate, period_ms, int8_error, tuple(problems))


def _int8_error(blob: bytes, float_blob: bytes, card: FirmwarePolicy, seed: int) -> ActionError:
    """The int8 blob's actions against the float32 blob's (in [-1, 1], before the action
    scale) over one twin episode that the float32 one drives."""
    int8 = BoardPolicy.from_bytes(blob, robot=card.robot)
    float32 = BoardPolicy.from_bytes(float_blob, robot=card.robot)
    discrete = card.algo.endswith("dqn")

    def stepper(policy: BoardPolicy) -> Any:
        def step(observation: np.ndarray) -> tuple[Any, np.ndarray]:
            action = policy.act(observation)
            values = np.array([action]) if discrete else policy.previous_action.copy()
            return action, values

        return step

    observations = episode_observations(card.robot, discrete, stepper(float32), seed=seed)
    float32.reset()
    return compare(stepper(float32), stepper(int8), observations, discrete)


# -- how long one step takes on the ESP32-S2 ----------------------------------------------

S2_FLOAT_MAC_PER_S = 6.43e6
S2_FLOAT_OP_PER_S = 5.5e6
S2_INT_MAC_PER_S = 136.63e6
"""ESP32-S2 at 240 MHz (an LX7 without an FPU: float is emulated in software), measured
multiply-adds per second: float 6.43 M, integer 136.63 M; float add 7.77 M and multiply
4.14 M, of which ``S2_FLOAT_OP_PER_S`` is the mean. Source: the operation benchmark table in
wled/WLED issue #4206 (code from esp32.com viewtopic.php?p=82090), October 2024."""
SOFT_FLOAT_OPS_PER_TRANSCENDENTAL = 15
"""expf and tanhf cost about this many soft-float operations each (a range reduction and a
degree-5 to -7 polynomial, as newlib's): an assumption, not a measurement."""
S2_FLASH_BYTES_PER_S = 40e6
"""Weights that live in flash stream through the cache over quad SPI at 80 MHz: 40 MB/s at
best (ESP32-S2 datasheet: QSPI flash up to 80 MHz); cache misses make it slower."""
S2_SRAM_FOR_POLICY = 128 * 1024
"""Weights up to this size are copied into SRAM at load (the S2 has 320 KB, WiFi, FreeRTOS
and the firmware need the rest): an assumption; larger ones are read from flash or PSRAM."""


@dataclass(frozen=True)
class StepEstimate:
    """One policy step on an ESP32-S2 at 240 MHz, counted from the shapes."""

    macs: int
    transcendentals: int
    float_ops: int
    """Soft-float operations besides the MACs: normalisation, gates, (de)quantisation."""
    weight_bytes: int
    in_sram: bool
    compute_ms: float
    streaming_ms: float

    @property
    def total_ms(self) -> float:
        return self.compute_ms + self.streaming_ms


def esp32s2_step_estimate(card: FirmwarePolicy) -> StepEstimate:
    """Counted operations of one step of ``card``'s policy, priced at the S2's measured
    rates (the constants above). float32 weights: every MAC is a soft-float multiply-add;
    int8: an integer one, plus per matrix product a soft-float quantisation of the input and
    a dequantisation of each output."""
    hidden, layers, obs = card.gru_width, card.gru_layers, card.observation_dim
    gru_inputs = [obs + (card.action_dim if card.algo.startswith("ra-") else 0)]
    gru_inputs += [hidden] * max(layers - 1, 0)
    linear_inputs = [obs + hidden, *card.widths[:-1]]
    transcendentals = 3 * hidden * layers + (0 if card.algo.endswith("dqn") else card.action_dim)
    float_ops = 2 * obs + 5 * hidden * layers + sum(card.widths)  # normalise, gates, ReLU/bias
    int8 = card.weights == "int8"
    if int8:
        vectors = [*gru_inputs, *([hidden] * layers), *linear_inputs]  # each product's input
        rows = 2 * 3 * hidden * layers + sum(card.widths)
        float_ops += 4 * sum(vectors) + 3 * rows  # |x|, max, scale, round; scale, add
    mac_rate = S2_INT_MAC_PER_S if int8 else S2_FLOAT_MAC_PER_S
    soft_ops = float_ops + SOFT_FLOAT_OPS_PER_TRANSCENDENTAL * transcendentals
    compute_s = card.macs_per_step / mac_rate + soft_ops / S2_FLOAT_OP_PER_S
    in_sram = card.weight_bytes <= S2_SRAM_FOR_POLICY
    streaming_s = 0.0 if in_sram else card.weight_bytes / S2_FLASH_BYTES_PER_S
    return StepEstimate(
        macs=card.macs_per_step,
        transcendentals=transcendentals,
        float_ops=float_ops,
        weight_bytes=card.weight_bytes,
        in_sram=in_sram,
        compute_ms=compute_s * 1e3,
        streaming_ms=streaming_s * 1e3,
    )
