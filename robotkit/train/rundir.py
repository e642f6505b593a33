"""The run directory: resolved config, metrics, atomic checkpoints, the encoder artefact.

Layout::

    RUN/
      config.json            the resolved TrainConfig (+ format version)
      encoder.npz, .json     the frozen GRU and its content hash (R-/RA- algorithms)
      metrics.csv            one row per finished episode, evaluation and device fault
      draws.csv              a randomised twin's draws, one row per finished episode
      faults.csv             one row per device fault (``robotkit.train.link``)
      checkpoints/
        latest               name of the newest complete checkpoint
        step_00010000/       policy.pt, agent.pt, state.json, replay/*.npy
        best                 name of the folder holding the best-evaluated policy
        best_step_00005000/  policy.pt, state.json (step, eval mean and std)

The folder itself is made in a hidden sibling and renamed into place, so an interrupted
start leaves no half-made run; one that stopped before its first checkpoint is started
again by ``--resume``.

A checkpoint is written into a temporary folder and renamed into place, then ``latest`` is
replaced atomically, then all but the newest two checkpoints go: a kill at any moment leaves
``latest`` naming a complete checkpoint (or none), and metrics rows past it are dropped on
resume. Each checkpoint's ``state.json`` records the SHA-256 of its other files; a damaged
or missing file (or a ``latest`` naming a missing folder) makes :meth:`RunDir.intact_checkpoint`
fall back to the previous intact checkpoint, with a logged warning naming the file.
The best policy (the highest evaluation mean so far, policy weights only) is written the
same way and survives checkpoint clean-up; ``load_policy("best")`` reads it. A kill can
leave it from a step past ``latest``: it is still a policy that was evaluated.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import logging
import math
import os
import pickle
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from robotkit.agents.encoder import GRUEncoder
from robotkit.agents.policy import TorchPolicy, build_policy
from robotkit.agents.registry import get_algo
from robotkit.atomic import atomic_write_text, read_json
from robotkit.errors import first_line
from robotkit.train.config import TrainConfig, check_discrete_steps

RUN_FORMAT_VERSION = 1
"""Version of the run directory layout."""

log = logging.getLogger(__name__)

FILES_KEY = "files"
"""``state.json``'s record of its checkpoint's other files: relative path → SHA-256."""

STEP_PREFIX, BEST_PREFIX = "step_", "best_step_"

METRIC_FIELDS = (
    "steps",
    "episode",
    "episode_return",
    "episode_length",
    "eval_mean",
    "eval_std",
    "critic_loss",
    "actor_loss",
    "q_loss",
    "alpha",
    "steps_per_s",
    "safety_trips",
    "mean_abs_delta_action",
    "device_faults",
    "downtime_s",
    "interrupted_steps",
    "time_s",
)
"""Columns of ``metrics.csv``; a row leaves the columns it has no value for empty. A fault
ridden through is a row of its own: ``device_faults`` (the run's so far), ``downtime_s``
(this one's) and ``interrupted_steps`` (of the training episode it cut short)."""


class RunDir:
    """One training run's folder (see the module docstring)."""

    def __init__(self, path: Path, config: TrainConfig) -> None:
        self.path = path
        self.config = config
        self._unknown_draws_said: set[str] = set()
        self._draws_header: tuple[str, ...] | None = None

    @property
    def name(self) -> str:
        return self.path.resolve().name

    @property
    def checkpoints(self) -> Path:
        return self.path / "checkpoints"

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.csv"

    # -- create and open -------------------------------------------------------------------

    @classmethod
    def create(cls, path: Path, config: TrainConfig) -> RunDir:
        """A new run in ``path`` (absent or empty); ValueError if it already holds one.

        The folder is filled in a hidden sibling and renamed into place, so an interrupt
        (Ctrl-C, a kill) leaves either no run or a whole one."""
        if (path / "config.json").exists():
            raise ValueError(
                f"{path} already holds a run; pass --resume to continue it (or to start it "
                "again if it has no checkpoint yet) or pick another --run-dir"
            )
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise ValueError(f"{path} exists and is not an empty folder; pick another --run-dir")
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.creating-", dir=path.parent))
        try:
            staging.chmod(0o777 & ~_umask())  # mkdtemp makes it 0700
            (staging / "checkpoints").mkdir()
            cls(staging, config).write_config(config)
            with (staging / "metrics.csv").open("w", newline="") as handle:
                csv.writer(handle).writerow(METRIC_FIELDS)
            staging.replace(path)  # an empty folder at ``path`` is replaced
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        return cls(path, config)

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """The run in ``path``; ValueError if ``path`` is not a robotkit run directory."""
        path = Path(path)
        config_path = path / "config.json"
        if not path.is_dir() or not config_path.is_file():
            raise ValueError(f"{path} is not a robotkit run directory (no config.json)")
        data = read_json(config_path)
        try:
            version = data.pop("format_version", None)
            config = TrainConfig.from_json(json.dumps(data))
        except (ValueError, TypeError) as error:
            raise ValueError(f"{config_path} is not a robotkit run config: {error}") from error
        if version != RUN_FORMAT_VERSION:
            raise ValueError(f"{path}: run format {version} is not {RUN_FORMAT_VERSION}")
        return cls(path, config)

    def write_config(self, config: TrainConfig) -> None:
        data = json.loads(config.to_json())
        data["format_version"] = RUN_FORMAT_VERSION
        atomic_write_text(self.path / "config.json", json.dumps(data, indent=2) + "\n")
        self.config = config

    def check_matches(self, robot: str, algo: str) -> None:
        """ValueError unless this run trains ``algo`` on ``robot``."""
        if (self.config.robot, self.config.algo) != (robot, algo):
            raise ValueError(
                f"{self.path} is a {self.config.robot} {self.config.algo} run, not {robot} {algo}"
            )

    # -- the encoder -----------------------------------------------------------------------

    def has_encoder(self) -> bool:
        return (self.path / "encoder.json").is_file()

    def save_encoder(self, encoder: GRUEncoder) -> str:
        return encoder.save(self.path)

    def load_encoder(self) -> GRUEncoder:
        return GRUEncoder.load(self.path)

    # -- checkpoints -----------------------------------------------------------------------

    def _pointed(self, pointer_name: str) -> Path | None:
        """The complete folder that the pointer file ``pointer_name`` names, if any."""
        name = self._pointer_target(pointer_name)
        if name is None:
            return None
        folder = self.checkpoints / name
        return folder if (folder / "state.json").is_file() else None

    def _pointer_target(self, pointer_name: str) -> str | None:
        """The folder name the pointer file ``pointer_name`` holds (None without one)."""
        pointer = self.checkpoints / pointer_name
        if not pointer.is_file():
            return None
        return pointer.read_text(errors="replace").strip() or None

    def latest_checkpoint(self) -> Path | None:
        return self._pointed("latest")

    def completed_steps(self) -> int:
        """The env step of the checkpoint ``latest`` names, 0 before the first: where a
        resume starts (read from the name, not verified)."""
        name = self._pointer_target("latest") or ""
        digits = name.removeprefix(STEP_PREFIX)
        return int(digits) if name.startswith(STEP_PREFIX) and digits.isdigit() else 0

    def best_policy_folder(self) -> Path | None:
        """The folder of the best-evaluated policy so far, or None before the first eval."""
        return self._pointed("best")

    def step_checkpoints(self) -> list[Path]:
        """Every ``step_*`` folder, newest first (complete or not)."""
        if not self.checkpoints.is_dir():
            return []
        folders = [
            folder
            for folder in self.checkpoints.iterdir()
            if folder.is_dir() and folder.name.startswith(STEP_PREFIX)
        ]
        return sorted(folders, key=lambda folder: folder.name, reverse=True)

    def intact_checkpoint(self) -> Path | None:
        """The checkpoint to resume from: the one ``latest`` names, or, if that one is
        missing or damaged, the newest intact earlier one (a logged warning says which file
        was wrong and where it fell back to); None if the run has no checkpoint at all.
        ValueError naming the damaged file if no checkpoint is intact."""
        named = self._pointer_target("latest")
        candidates = self.step_checkpoints()
        if named is not None:
            first = self.checkpoints / named
            candidates = [first, *(folder for folder in candidates if folder != first)]
        problems: list[str] = []
        if named is not None and not (self.checkpoints / named).is_dir():
            problems.append(f"{self.checkpoints / 'latest'} names {named}, which is missing")
            candidates = candidates[1:]
        for folder in candidates:
            try:
                check_checkpoint(folder)
            except ValueError as error:
                problems.append(str(error))
                continue
            if problems:
                log.warning("%s; falling back to %s", problems[0], folder.name)
            return folder
        if problems:
            raise ValueError(f"{problems[0]}, and no earlier checkpoint is intact")
        return None

    def checkpoint_path(self, name: str = "latest") -> Path:
        """The checkpoint folder called ``name`` (``latest``, ``best`` or a folder name),
        checked (:func:`check_checkpoint`); ``latest`` falls back to the newest intact one.
        ValueError if absent or damaged."""
        if name == "latest":
            folder = self.intact_checkpoint()
        elif name == "best":
            folder = self._pointed(name)
        else:
            folder = self.checkpoints / name
        if folder is None or not (folder / "state.json").is_file():
            if name == "best":
                raise ValueError(
                    f"{self.path} has no best policy yet: no evaluation has run "
                    "(one runs every --eval-interval steps)"
                )
            raise ValueError(f"{self.path} has no checkpoint {name!r} yet")
        if name != "latest":
            check_checkpoint(folder)
        return folder

    def save_checkpoint(
        self,
        step: int,
        policy: TorchPolicy,
        agent_state: Mapping[str, Any],
        state: Mapping[str, Any],
        write_replay: Any,
    ) -> Path:
        """Write a complete checkpoint atomically; ``write_replay(folder)`` saves replay."""

        def write(folder: Path) -> None:
            torch.save(policy.state_dict(), folder / "policy.pt")
            torch.save(dict(agent_state), folder / "agent.pt")
            write_replay(folder / "replay")
            _write_state(folder, state)

        return self._publish(f"{STEP_PREFIX}{step:09d}", "latest", write)

    def save_best_policy(self, step: int, policy: TorchPolicy, mean: float, std: float) -> Path:
        """Write ``policy`` as the run's best (evaluated at ``step`` with ``mean`` ± ``std``),
        atomically, then drop the previous best."""

        def write(folder: Path) -> None:
            torch.save(policy.state_dict(), folder / "policy.pt")
            _write_state(folder, {"step": step, "eval_mean": mean, "eval_std": std})

        return self._publish(f"{BEST_PREFIX}{step:09d}", "best", write)

    def _publish(self, name: str, pointer: str, write: Callable[[Path], None]) -> Path:
        """Fill ``checkpoints/name`` through a temporary folder and a rename, point the file
        ``pointer`` at it (atomically), then remove the older folders of its kind: ``best``
        keeps only the new one, ``latest`` also the one it named before, to fall back to."""
        prefix = STEP_PREFIX if pointer == "latest" else BEST_PREFIX
        final = self.checkpoints / name
        tmp = self.checkpoints / f".tmp-{name}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        write(tmp)
        if final.exists():
            shutil.rmtree(final)
        previous = self._pointed(pointer) if pointer == "latest" else None
        tmp.replace(final)
        atomic_write_text(self.checkpoints / pointer, name + "\n")
        kept = {name, previous.name if previous is not None else ""}
        for old in self.checkpoints.iterdir():
            stale = old.name.startswith(prefix) or old.name.startswith(f".tmp-{prefix}")
            if old.is_dir() and stale and old.name not in kept:
                shutil.rmtree(old, ignore_errors=True)
        return final

    def best_eval(self) -> tuple[int, float] | None:
        """(step, eval mean) of the best policy saved so far, or None."""
        folder = self.best_policy_folder()
        if folder is None:
            return None
        record = read_json(folder / "state.json")
        try:
            return int(record["step"]), float(record["eval_mean"])
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{folder / 'state.json'} lacks a step and eval_mean") from error

    def load_checkpoint(self, folder: Path) -> tuple[dict[str, Any], dict[str, Any], dict]:
        """(policy state dict, agent state, trainer state) of the checkpoint in ``folder``;
        ValueError naming the file that cannot be read."""
        policy_state = load_torch_file(folder / "policy.pt")
        agent_state = load_torch_file(folder / "agent.pt")
        state = read_json(folder / "state.json")
        return policy_state, agent_state, state

    def build_policy(self) -> TorchPolicy:
        """The run's policy with fresh actor weights and the run's own encoder; ValueError
        for a discrete run trained on another action table than its robot's now."""
        check_discrete_steps(self.config, str(self.path))
        info = get_algo(self.config.algo)
        encoder = self.load_encoder() if info.encoder.startswith("gru") else None
        return build_policy(self.config, encoder=encoder, run_name=self.name)

    def load_policy(self, checkpoint: str = "latest") -> TorchPolicy:
        """The acting policy as saved in a checkpoint (eval mode, no gradients)."""
        folder = self.checkpoint_path(checkpoint)
        policy = self.build_policy()
        weights = folder / "policy.pt"
        try:
            policy.load_state_dict(load_torch_file(weights))
        except RuntimeError as error:  # the right file format, the wrong network
            raise ValueError(f"{weights} does not fit this run's policy: {error}") from error
        policy.eval()
        policy.requires_grad_(False)
        return policy

    # -- metrics ---------------------------------------------------------------------------

    def append_metrics(self, row: Mapping[str, Any]) -> None:
        """Append one row (missing columns empty, floats compact); flushed at once."""
        unknown = set(row) - set(METRIC_FIELDS)
        if unknown:
            raise KeyError(f"unknown metrics columns: {sorted(unknown)}")
        values = [_format(row.get(name)) for name in METRIC_FIELDS]
        with self.metrics_path.open("a", newline="") as handle:
            handle.write(_csv_line(values))

    def read_metrics(self) -> list[dict[str, float]]:
        """Every complete row of ``metrics.csv`` as floats (NaN for empty cells)."""
        return read_metrics(self.metrics_path)

    @property
    def faults_path(self) -> Path:
        """The log of device faults (``robotkit.train.link``)."""
        return self.path / "faults.csv"

    def truncate_metrics(self, last_step: int) -> None:
        """Drop rows after ``last_step`` (and any half-written line) before a resume, in
        ``metrics.csv``, ``draws.csv`` and ``faults.csv``: the resumed run goes on from its
        checkpoint, and its counts of faults with it."""
        _truncate(self.metrics_path, METRIC_FIELDS, last_step)
        if self.draws_path.is_file():
            _truncate(self.draws_path, _header(self.draws_path), last_step)
        if self.faults_path.is_file():
            _truncate_log(self.faults_path, last_step)

    # -- domain randomisation --------------------------------------------------------------

    @property
    def draws_path(self) -> Path:
        return self.path / "draws.csv"

    def append_draws(self, step: int, episode: int, draws: Mapping[str, float]) -> None:
        """A training episode's draws on a randomised twin (``info["randomized"]``) as a row
        of ``draws.csv``: ``steps, episode`` and a column per draw, those of its first row.
        A draw that column has not (a resume on another realism) is left out, and said."""
        path = self.draws_path
        if self._draws_header is None:  # read once a session, not every episode
            if not path.is_file():
                atomic_write_text(path, _csv_line(("steps", "episode", *draws)))
            self._draws_header = _header(path)
        header = self._draws_header
        unknown = sorted(set(draws) - set(header) - self._unknown_draws_said)
        if unknown:  # said once a session, not every episode
            log.warning("%s has no column for the draws %s: left out", path, ", ".join(unknown))
            self._unknown_draws_said.update(unknown)
        row = {"steps": step, "episode": episode, **draws}
        with path.open("a", newline="") as handle:
            handle.write(_csv_line([_format(row.get(name)) for name in header]))

    def read_draws(self) -> list[dict[str, float]]:
        """Every complete row of ``draws.csv`` as floats (none if the twin drew nothing)."""
        return read_metrics(self.draws_path)


def read_metrics(path: Path) -> list[dict[str, float]]:
    """The complete rows of a ``metrics.csv`` as floats (NaN for empty cells)."""
    rows: list[dict[str, float]] = []
    if not path.is_file():
        return rows
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            return rows
        for values in reader:
            if len(values) != len(header):
                continue
            try:
                rows.append(
                    {
                        name: float(value) if value else math.nan
                        for name, value in zip(header, values, strict=True)
                    }
                )
            except ValueError:
                continue
    return rows


def _csv_line(values: Sequence[Any]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer).writerow(values)
    return buffer.getvalue()


def _header(path: Path) -> tuple[str, ...]:
    with path.open(newline="") as handle:
        return tuple(next(csv.reader(handle), ()))


def _truncate(path: Path, columns: Sequence[str], last_step: int) -> None:
    """Rewrite the CSV at ``path`` under ``columns`` with the rows up to ``last_step``."""
    rows = [row for row in read_metrics(path) if row["steps"] <= last_step]
    # a run begun before a column existed has no value for it
    lines = [_csv_line([_format(row.get(name)) for name in columns]) for row in rows]
    atomic_write_text(path, _csv_line(columns) + "".join(lines))


def _truncate_log(path: Path, last_step: int) -> None:
    """Rewrite a CSV log whose first column is the step (text in its other columns) with
    its header and the complete rows up to ``last_step``."""
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        return
    header, kept = rows[0], []
    for row in rows[1:]:
        with contextlib.suppress(ValueError, IndexError):
            if len(row) == len(header) and int(row[0]) <= last_step:
                kept.append(row)
    atomic_write_text(path, "".join(_csv_line(row) for row in [header, *kept]))


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def load_policy(run_dir: Path, checkpoint: str = "latest") -> TorchPolicy:
    """Rebuild the acting policy of the run in ``run_dir`` from one of its checkpoints.

    ``checkpoint`` is ``"latest"``, ``"best"`` or a checkpoint's folder name
    (``step_00010000``). A directory that is not a robotkit run gives a ValueError saying so.
    """
    return RunDir.open(Path(run_dir)).load_policy(checkpoint)


# -- reading back what a run wrote ---------------------------------------------------------


def load_torch_file(path: Path) -> Any:
    """``torch.load(path, weights_only=True)``; ValueError naming the file if it is missing,
    empty or damaged (PyTorch's own error says only "failed reading zip archive")."""
    if not path.is_file():
        raise ValueError(f"{path} is missing")
    if path.stat().st_size == 0:
        raise ValueError(f"{path} is empty")
    try:
        return torch.load(path, weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile) as error:
        detail = first_line(error)
        raise ValueError(
            f"{path} is damaged or cut short: not a readable PyTorch file ({detail})"
        ) from None


def check_checkpoint(folder: Path) -> None:
    """ValueError naming the first file of the checkpoint in ``folder`` that is missing or
    damaged: its ``state.json`` must parse and every file it records must match its
    SHA-256. Checkpoints from before the record existed have their ``.pt`` files loaded."""
    if not folder.is_dir():
        raise ValueError(f"{folder} is missing")
    state = read_json(folder / "state.json")
    files = state.get(FILES_KEY)
    if files is None:  # an older checkpoint: the .pt files must at least load
        for name in ("policy.pt", "agent.pt"):
            if name == "policy.pt" or (folder / name).exists():
                load_torch_file(folder / name)
        return
    if not isinstance(files, dict):
        raise ValueError(f"{folder / 'state.json'} is damaged: its {FILES_KEY!r} is no mapping")
    for name, digest in files.items():
        path = folder / name
        if not path.is_file():
            raise ValueError(f"{path} is missing")
        if file_digest(path) != digest:
            size = path.stat().st_size
            what = "empty" if size == 0 else f"damaged or cut short ({size:,} bytes)"
            raise ValueError(f"{path} is {what}: its SHA-256 differs from the one recorded")


def file_digest(path: Path) -> str:
    """``sha256:<hex>`` of the file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return "sha256:" + digest.hexdigest()


def _write_state(folder: Path, state: Mapping[str, Any]) -> None:
    """``state.json`` of a checkpoint being written, recording the digest of each other
    file in ``folder``; written last, so its presence marks a complete checkpoint."""
    files = {
        path.relative_to(folder).as_posix(): file_digest(path)
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }
    record = {**state, FILES_KEY: files}
    (folder / "state.json").write_text(json.dumps(record, indent=2) + "\n")


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current
