"""``robotkit sweep``: robots (or Gymnasium tasks) x algorithms x seeds x any trainer option,
each trial one ordinary run directory, run as Ray tasks of one CPU each.

Ray is the engine, not a scheduler of robotkit's own: ``ray.init()`` starts a local Ray on a
laptop, and ``--address`` / ``RAY_ADDRESS`` joins a cluster, with the same command (the
sweep folder must then be on storage every node sees). Without Ray installed the trials run
one after another, and the sweep says so.

A trial is a ``robotkit train`` process. Rerunning a sweep into the same folder skips the
trials that finished, resumes the interrupted ones from their checkpoints and starts the rest;
a trial that fails is retried once (resumed if it left a checkpoint) and then reported.
``robotkit report SWEEP_DIR`` tabulates it.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from robotkit.atomic import atomic_write_text

SWEEP_FILE = "sweep.json"
RESULTS_FILE = "results.json"
RAY_HINT = "pip install 'robotkit[sweep]'"


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-2"`` -> (0, 1, 2); ``"0,3,7"`` -> (0, 3, 7); both may mix: ``"0-1,5"``."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            first, dash, last = part.strip().partition("-")
            if dash and first:
                seeds += range(int(first), int(last) + 1)
            else:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"seeds must look like 0-2 or 0,3,7; got {text!r}") from None
    if not seeds:
        raise ValueError(f"no seeds in {text!r}")
    return tuple(dict.fromkeys(seeds))


def parse_axis(text: str) -> tuple[str, tuple[str, ...]]:
    """``"grad-clip=0.1,none"`` -> ("grad-clip", ("0.1", "none")): a trainer option swept."""
    name, _, values = text.partition("=")
    name = name.strip().removeprefix("--")
    options = tuple(v.strip() for v in values.split(",") if v.strip())
    if not name or not options:
        raise ValueError(f"an axis is OPTION=V1,V2,...; got {text!r}")
    return name, options


def parse_option(text: str) -> tuple[str, str]:
    """``"warmup-steps=1000"`` -> ("warmup-steps", "1000"): a trainer option every trial gets
    (its value is taken whole: ``hidden=64,64`` is one value)."""
    name, equals, value = text.partition("=")
    name = name.strip().removeprefix("--")
    if not name or not equals or not value.strip():
        raise ValueError(f"an option is OPTION=VALUE; got {text!r}")
    return name, value.strip()


@dataclass(frozen=True)
class Trial:
    """One run of the sweep."""

    robot: str
    algo: str
    seed: int
    steps: int
    options: tuple[tuple[str, str], ...] = ()
    """Trainer options (name without dashes, value), fixed and swept."""
    swept: tuple[str, ...] = ()
    """The names among ``options`` that are axes (they go into the run's name)."""

    @property
    def name(self) -> str:
        task = self.robot.replace(":", "-").replace("/", "-")
        axes = "".join(f"-{k}{v}" for k, v in self.options if k in self.swept)
        return f"{task}-{self.algo}{axes}-seed{self.seed}"

    def command(self, run_dir: Path, resume: bool) -> list[str]:
        base = [sys.executable, "-m", "robotkit", "train", self.robot, "--algo", self.algo]
        base += ["--steps", str(self.steps), "--run-dir", str(run_dir), "--quiet"]
        if resume:
            return [*base, "--resume"]
        options = [part for name, value in self.options for part in (f"--{name}", value)]
        return [*base, "--seed", str(self.seed), *options]


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: the product of its lists and of its axes' values."""

    robots: tuple[str, ...]
    algos: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int
    options: Mapping[str, str] = field(default_factory=dict)
    """Trainer options every trial gets (``warmup-steps`` -> ``"1000"``)."""
    axes: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Trainer options swept (``grad-clip`` -> ``("0.1", "none")``)."""

    def __post_init__(self) -> None:
        if not self.robots or not self.algos or not self.seeds:
            raise ValueError("a sweep needs at least one robot, one algorithm and one seed")
        if self.steps < 1:
            raise ValueError("a sweep's --steps must be at least 1")
        clash = set(self.options) & set(self.axes)
        if clash:
            raise ValueError(f"{', '.join(sorted(clash))}: both a fixed option and an axis")
        reserved = {"seed", "steps", "run-dir", "algo", "resume"} & {*self.options, *self.axes}
        if reserved:
            raise ValueError(f"{', '.join(sorted(reserved))} are the sweep's own; not options")

    def trials(self) -> list[Trial]:
        axis_names = tuple(self.axes)
        fixed = tuple(self.options.items())
        trials = []
        for robot, algo, values, seed in itertools.product(
            self.robots, self.algos, itertools.product(*self.axes.values()), self.seeds
        ):
            swept = tuple(zip(axis_names, values, strict=True))
            trials.append(Trial(robot, algo, seed, self.steps, fixed + swept, axis_names))
        return trials

    def to_json(self) -> str:
        data = asdict(self)
        data["axes"] = {k: list(v) for k, v in self.axes.items()}
        return json.dumps(data, indent=2) + "\n"

    @classmethod
    def from_toml(cls, path: Path) -> SweepSpec:
        """``robots``, ``algos``, ``seeds`` (a list or ``"0-2"``), ``steps``, and tables
        ``[options]`` (fixed) and ``[axes]`` (lists of values)."""
        try:
            import tomllib
        except ImportError:  # Python 3.10
            raise ValueError("a sweep TOML file needs Python 3.11 or later") from None
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as error:
            raise ValueError(f"{path}: {error}") from error
        unknown = set(data) - {"robots", "algos", "seeds", "steps", "options", "axes"}
        if unknown:
            raise ValueError(f"{path}: unknown keys {', '.join(sorted(unknown))}")
        seeds = data.get("seeds", [0])
        return cls(
            robots=tuple(data.get("robots", ["pendulum"])),
            algos=tuple(data.get("algos", ["r-td3"])),
            seeds=parse_seeds(seeds) if isinstance(seeds, str) else tuple(map(int, seeds)),
            steps=int(data.get("steps", 200_000)),
            options={k: str(v) for k, v in data.get("options", {}).items()},
            axes={k: tuple(map(str, v)) for k, v in data.get("axes", {}).items()},
        )


@dataclass(frozen=True)
class TrialResult:
    name: str
    status: str
    """``done`` (trained now), ``skipped`` (had finished), or ``failed``."""
    attempts: int
    seconds: float
    message: str = ""


INTERRUPT_GRACE_S = 300.0
"""How long an interrupted sweep waits for its running trial to save a checkpoint."""


def trained_steps(run_dir: Path) -> int:
    """Env steps of the last checkpoint of the run in ``run_dir`` (0 where there is none
    yet): what a resume keeps, so a trial counts as trained once it reaches its steps."""
    pointer = run_dir / "checkpoints" / "latest"
    try:
        name = pointer.read_text().strip()
    except (OSError, UnicodeDecodeError):
        return 0
    digits = name.removeprefix("step_")
    return int(digits) if name.startswith("step_") and digits.isdigit() else 0


def run_trial(trial: Trial, run_dir: Path, attempts: int = 2) -> TrialResult:
    """Train one trial into ``run_dir``: skip it if finished, resume it if it has a
    checkpoint, else start it; one retry after a failure (this function runs inside a Ray
    task, or in-process without Ray). A KeyboardInterrupt is passed on to the trial, which
    saves a checkpoint, and raised once it has."""
    start = time.monotonic()
    if trained_steps(run_dir) >= trial.steps:
        return TrialResult(trial.name, "skipped", 0, 0.0)
    message = ""
    for attempt in range(1, attempts + 1):
        resume = (run_dir / "checkpoints" / "latest").is_file()
        if not resume:
            shutil.rmtree(run_dir, ignore_errors=True)  # a start that left no checkpoint
        returncode, stderr = _train(trial.command(run_dir, resume))
        if returncode == 0:
            return TrialResult(trial.name, "done", attempt, time.monotonic() - start)
        message = (stderr.strip().splitlines() or ["no message"])[-1]
    return TrialResult(trial.name, "failed", attempts, time.monotonic() - start, message)


def _train(command: list[str]) -> tuple[int, str]:
    """Run one ``robotkit train`` process: (exit status, stderr). It has a session of its
    own, so a Ctrl-C reaches it once, from here: it then saves its checkpoint, which
    ``subprocess.run`` would have cut short by killing it."""
    process = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        _, stderr = process.communicate()
    except KeyboardInterrupt:
        stop_trial(process)
        raise
    return process.returncode, stderr


def stop_trial(process: subprocess.Popen[str]) -> None:
    """Ctrl-C a trial's ``robotkit train`` (it saves its checkpoint) and wait for it; kill
    it if it has not stopped within :data:`INTERRUPT_GRACE_S` (``sweep`` and ``tune``)."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        process.communicate(timeout=INTERRUPT_GRACE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _ray(address: str | None, cpus: int | None) -> Any:
    import ray

    if not ray.is_initialized():
        target = address or os.environ.get("RAY_ADDRESS")
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if target is None:
            if cpus is not None:
                kwargs["num_cpus"] = cpus
            # Ray starts its workers at niceness 15 to keep its own daemons responsive; here
            # the trials are the work, and niced ones starve beside any other busy process
            os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(address=target, **kwargs)
    return ray


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


ProgressFn = Callable[[str], None]


def _progress_line(trials: Sequence[Trial], out: Path, results: Iterable[TrialResult]) -> str:
    """Trials trained to their steps (failed ones apart) and the steps their checkpoints
    hold, of the whole sweep."""
    ended = list(results)
    bad = len(failed(ended))
    total = sum(t.steps for t in trials)
    done = sum(min(trained_steps(out / t.name), t.steps) for t in trials)
    return (
        f"sweep: {len(ended) - bad}/{len(trials)} trials finished"
        + (f", {bad} failed" if bad else "")
        + f", {done:,}/{total:,} steps ({100.0 * done / max(total, 1):.0f}%)"
    )


def run_sweep(
    spec: SweepSpec,
    out: Path,
    address: str | None = None,
    cpus: int | None = None,
    use_ray: bool = True,
    progress: ProgressFn = print,
    progress_interval_s: float = 30.0,
) -> list[TrialResult]:
    """Run every trial of ``spec`` into ``out`` (see the module docstring); the results in
    trial order, also written to ``out/results.json``."""
    out.mkdir(parents=True, exist_ok=True)
    previous = out / SWEEP_FILE
    if previous.is_file() and previous.read_text() != spec.to_json():
        raise ValueError(f"{out} holds another sweep ({SWEEP_FILE} differs); pick another --out")
    atomic_write_text(previous, spec.to_json())
    trials = spec.trials()
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ValueError("two trials would share a run directory; make the axes' values differ")
    if use_ray and ray_available():
        results = _run_on_ray(trials, out, address, cpus, progress, progress_interval_s)
    else:
        reason = "--no-ray" if not use_ray else f"Ray is not installed ({RAY_HINT})"
        progress(f"sweep: {reason}: the {len(trials)} trials run one after another")
        results = []
        for trial in trials:
            results.append(run_trial(trial, out / trial.name))
            progress(describe(results[-1]))
            progress(_progress_line(trials, out, results))
    atomic_write_text(out / RESULTS_FILE, json.dumps([asdict(r) for r in results], indent=2))
    return results


def _run_on_ray(
    trials: Sequence[Trial],
    out: Path,
    address: str | None,
    cpus: int | None,
    progress: ProgressFn,
    interval_s: float,
) -> list[TrialResult]:
    started_here = not _ray_initialized()
    ray = _ray(address, cpus)
    try:
        return _wait_for_trials(ray, trials, out, progress, interval_s)
    finally:
        if started_here:
            ray.shutdown()


def _ray_initialized() -> bool:
    import ray

    return bool(ray.is_initialized())


def _wait_for_trials(
    ray: Any, trials: Sequence[Trial], out: Path, progress: ProgressFn, interval_s: float
) -> list[TrialResult]:
    remote = ray.remote(num_cpus=1, max_retries=0)(run_trial)
    pending = {remote.remote(trial, out / trial.name): index for index, trial in enumerate(trials)}
    progress(f"sweep: {len(trials)} trials on Ray ({ray.cluster_resources().get('CPU', 0):g} CPUs)")
    results: list[TrialResult | None] = [None] * len(trials)
    last_line = time.monotonic()
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=min(interval_s, 5.0))
        for reference in ready:
            index = pending.pop(reference)
            result: TrialResult = ray.get(reference)
            results[index] = result
            progress(describe(result))
        if time.monotonic() - last_line >= interval_s or not pending:
            last_line = time.monotonic()
            progress(_progress_line(trials, out, [r for r in results if r is not None]))
    return [r for r in results if r is not None]


def describe(result: TrialResult) -> str:
    if result.status == "failed":
        return f"  {result.name}: failed after {result.attempts} attempts: {result.message}"
    if result.status == "skipped":
        return f"  {result.name}: already trained"
    retried = f" (attempt {result.attempts})" if result.attempts > 1 else ""
    return f"  {result.name}: trained in {result.seconds:.0f} s{retried}"


def failed(results: Iterable[TrialResult]) -> list[TrialResult]:
    return [r for r in results if r.status == "failed"]
