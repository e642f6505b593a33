"""``robotkit tune``: a hyperparameter search with Optuna (RL Zoo's way), trial by trial.

Each trial is an ordinary ``robotkit train`` run directory with the settings Optuna's TPE
sampler suggests from the ``--param`` ranges. While it trains, its evaluations (read from
its ``metrics.csv``) are reported to Optuna, and a trial the pruner judges hopeless (by
default the median rule: worse than the median of earlier trials at the same step) is
stopped with a Ctrl-C, so it saves its checkpoint, and marked pruned. A trial's value is the
mean of its last ``OBJECTIVE_EVALUATIONS`` evaluations: one evaluation's 10 episodes are
noisy, and the last few say what the run ends with.

The study lives in ``OUT/study.db`` (SQLite), with the settings it was made with, and trial
N's run in ``OUT/trial-NNNN`` (its stderr in ``OUT/trial-NNNN.log``): rerunning the same
command goes on with the study where it stopped (other settings into the same folder are
refused), and a trial cut short by Ctrl-C or a crash is suggested again first and resumes
its run. Needs ``pip install 'robotkit[tune]'`` (optuna).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robotkit.train.rundir import read_metrics
from robotkit.train.sweep import stop_trial

OPTUNA_HINT = "pip install 'robotkit[tune]'"
STUDY_FILE = "study.db"
OBJECTIVE_EVALUATIONS = 3
"""A trial's value: the mean of its last this many evaluations."""
POLL_S = 1.0
"""How often a running trial's ``metrics.csv`` is read for new evaluations."""
RESERVED = frozenset({"seed", "steps", "run-dir", "algo", "resume", "quiet", "dry-run"})
"""Trainer options the tuner sets itself: neither a --param nor an --option."""
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
RANGE = re.compile(rf"(?:(?P<kind>log|int):)?(?P<low>{_NUMBER}):(?P<high>{_NUMBER})")
"""A --param range: ``LOW:HIGH``, ``log:LOW:HIGH`` or ``int:LOW:HIGH``; anything else is a
list of choices (``twin,twin://randomized`` included)."""


@dataclass(frozen=True)
class Param:
    """One searched trainer option: ``float``/``log``/``int`` over [low, high], or
    ``choice`` among ``choices`` (passed as given)."""

    name: str
    kind: str
    low: float = 0.0
    high: float = 0.0
    choices: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str) -> Param:
        """``learning-rate=log:1e-4:1e-3``, ``tau=0.002:0.02``, ``n-step=int:1:8`` or
        ``exploration-noise=gaussian,pink``."""
        name, _, spec = text.partition("=")
        name = name.strip().removeprefix("--")
        spec = spec.strip()
        if not name or not spec:
            raise ValueError(f"a --param is OPTION=RANGE; got {text!r}")
        if name in RESERVED:
            raise ValueError(f"{name} is the tuner's own; not a --param")
        ranged = RANGE.fullmatch(spec)
        if ranged is None:
            if spec.startswith(("log:", "int:")) or re.fullmatch(r"[^,]*:[^,/]*", spec):
                raise ValueError(
                    f"--param {text!r}: a range is LOW:HIGH, log:LOW:HIGH or int:LOW:HIGH"
                )
            choices = tuple(dict.fromkeys(part.strip() for part in spec.split(",") if part.strip()))
            if len(choices) < 2:
                raise ValueError(
                    f"--param {text!r}: a choice needs two values or more (a range is "
                    "LOW:HIGH); give a fixed value as --option"
                )
            return cls(name, "choice", choices=choices)
        kind = ranged["kind"] or "float"
        low, high = float(ranged["low"]), float(ranged["high"])
        if not low < high or (kind == "log" and low <= 0):
            raise ValueError(f"--param {text!r}: needs LOW < HIGH (and LOW > 0 for log)")
        return cls(name, kind, low, high)

    def suggest(self, trial: Any) -> str:
        """Optuna's suggestion for this trial, as the option's command-line value."""
        if self.kind == "choice":
            return str(trial.suggest_categorical(self.name, list(self.choices)))
        if self.kind == "int":
            return str(trial.suggest_int(self.name, int(self.low), int(self.high)))
        value = trial.suggest_float(self.name, self.low, self.high, log=self.kind == "log")
        return f"{value:.6g}"

    def example(self) -> str:
        """A value in range, to check the option before any trial."""
        if self.kind == "choice":
            return self.choices[0]
        return str(int(self.low)) if self.kind == "int" else f"{self.low:.6g}"


@dataclass(frozen=True)
class TuneSpec:
    """What a study searches: one task and algorithm, trials of ``steps`` each."""

    robot: str
    algo: str
    steps: int
    trials: int
    params: tuple[Param, ...]
    seed: int = 0
    options: Mapping[str, str] = field(default_factory=dict)
    """Trainer options every trial gets."""
    pruner: str = "median"
    prune_below: float | None = None
    """Also prune a trial whose evaluation falls below this (Optuna's threshold rule)."""

    def __post_init__(self) -> None:
        if not self.params:
            raise ValueError("a study needs at least one --param to search")
        if self.trials < 1 or self.steps < 1:
            raise ValueError("--trials and --steps must be at least 1")
        clash = {p.name for p in self.params} & set(self.options)
        if clash:
            raise ValueError(f"{', '.join(sorted(clash))}: both a fixed option and a --param")
        reserved = RESERVED & set(self.options)
        if reserved:
            raise ValueError(f"{', '.join(sorted(reserved))}: the tuner's own, not an --option")
        if self.pruner not in ("median", "none"):
            raise ValueError(f"--pruner is median or none, got {self.pruner!r}")

    def identity(self) -> dict[str, Any]:
        """What makes a study this one: a study folder holds the trials of one of these."""
        return {
            "robot": self.robot, "algo": self.algo, "steps": self.steps, "seed": self.seed,
            "options": dict(sorted(self.options.items())),
            "params": [[p.name, p.kind, p.low, p.high, list(p.choices)] for p in self.params],
        }  # fmt: skip

    def command(self, settings: Mapping[str, str], run_dir: Path, resume: bool) -> list[str]:
        base = [sys.executable, "-m", "robotkit", "train", self.robot, "--algo", self.algo]
        base += ["--steps", str(self.steps), "--run-dir", str(run_dir), "--quiet"]
        if resume:
            return [*base, "--resume"]
        chosen = {**self.options, **settings}
        options = [part for name, value in chosen.items() for part in (f"--{name}", value)]
        return [*base, "--seed", str(self.seed), *options]


def trial_folder(out: Path, trial: Any) -> Path:
    """Trial N's run directory: ``OUT/trial-NNNN``, or the one of the trial it resumes
    (an enqueued trial carries that folder's name)."""
    name = trial.user_attrs.get("run_dir") or f"trial-{trial.number:04d}"
    return out / name


def trial_value(evaluations: Sequence[float]) -> float:
    """The mean of the last :data:`OBJECTIVE_EVALUATIONS` evaluations."""
    last = list(evaluations)[-OBJECTIVE_EVALUATIONS:]
    return sum(last) / len(last) if last else math.nan


def _evaluations(run_dir: Path) -> list[tuple[int, float]]:
    rows = read_metrics(run_dir / "metrics.csv")
    return [(int(r["steps"]), r["eval_mean"]) for r in rows if not math.isnan(r["eval_mean"])]


class LiveTrials:
    """The trial processes running now, so that a Ctrl-C (which reaches only the tuner:
    each trial has a session of its own) is passed to all of them, whichever thread runs
    them."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.processes: set[subprocess.Popen[str]] = set()
        self.stopping = threading.Event()

    def add(self, process: subprocess.Popen[str]) -> None:
        with self.lock:
            self.processes.add(process)

    def remove(self, process: subprocess.Popen[str]) -> None:
        with self.lock:
            self.processes.discard(process)

    def signal_all(self) -> None:
        """Ctrl-C every trial (each saves its checkpoint), without waiting: from a signal
        handler, while the trials' threads still follow them."""
        self.stopping.set()
        with self.lock:
            running = list(self.processes)
        for process in running:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)

    def stop_all(self) -> None:
        """Ctrl-C every trial and wait until each has saved its checkpoint."""
        self.signal_all()
        with self.lock:
            running = list(self.processes)
        for process in running:
            stop_trial(process)


def _follow(
    process: subprocess.Popen[str], trial: Any, run_dir: Path, say: Callable[[str], None]
) -> int:
    """Report the running trial's evaluations as they come; stop it where the pruner says
    (``optuna.TrialPruned``). How many it reported."""
    import optuna

    reported = 0
    while process.poll() is None:
        time.sleep(POLL_S)
        for step, mean in _evaluations(run_dir)[reported:]:
            trial.report(mean, step)
            reported += 1
            if trial.should_prune():
                stop_trial(process)
                say(f"trial {trial.number} ({run_dir.name}) pruned at step {step:,}")
                raise optuna.TrialPruned(f"evaluation {mean:.1f} at step {step}")
    return reported


class TrialInterrupted(RuntimeError):  # noqa: N818 - a stop, not an error
    """The trial was stopped by a Ctrl-C of the tuner; it resumes on the next run."""


def run_trial(
    spec: TuneSpec, trial: Any, out: Path, say: Callable[[str], None], live: LiveTrials
) -> float:
    """Train one Optuna trial, reporting its evaluations; its value (raises
    ``optuna.TrialPruned`` when the pruner stops it, :class:`TrialInterrupted` on Ctrl-C,
    RuntimeError when training fails)."""
    settings = {param.name: param.suggest(trial) for param in spec.params}
    run_dir = trial_folder(out, trial)
    trial.set_user_attr("run_dir", run_dir.name)
    resume = (run_dir / "config.json").is_file()  # train --resume starts one with no checkpoint
    command = spec.command(settings, run_dir, resume)
    with run_dir.with_suffix(".log").open("a") as log:
        process = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=log, text=True,
            start_new_session=True,  # a Ctrl-C reaches it once, from the tuner
        )  # fmt: skip
        trial.set_user_attr("pid", process.pid)
        live.add(process)
        try:
            reported = _follow(process, trial, run_dir, say)
        except KeyboardInterrupt:  # in the main thread (--jobs 1): stop it, then say so
            trial.set_user_attr("interrupted", True)
            live.stop_all()
            raise
        finally:
            live.remove(process)
    if live.stopping.is_set():
        trial.set_user_attr("interrupted", True)
        raise TrialInterrupted(f"trial {trial.number} ({run_dir.name}) interrupted")
    if process.returncode != 0:
        lines = run_dir.with_suffix(".log").read_text().strip().splitlines()
        raise RuntimeError(f"trial {trial.number} ({run_dir.name}) failed: {lines[-1:]}")
    evaluations = _evaluations(run_dir)
    for step, mean in evaluations[reported:]:  # those of its last second
        trial.report(mean, step)
    if not evaluations:
        raise RuntimeError(
            f"trial {trial.number} ({run_dir.name}) recorded no evaluation: give --steps of "
            "at least one --eval-interval"
        )
    value = trial_value([mean for _, mean in evaluations])
    say(f"trial {trial.number} ({run_dir.name}): {value:.1f}  {settings}")
    return value


def _pruner(spec: TuneSpec) -> Any:
    import optuna

    rules: list[Any] = []
    if spec.pruner == "median":
        # RL Zoo's rule: judge from the sixth trial on, after a third of the steps
        median = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=spec.steps // 3)
        rules.append(median)
    if spec.prune_below is not None:
        rules.append(optuna.pruners.ThresholdPruner(lower=spec.prune_below))
    if not rules:
        return optuna.pruners.NopPruner()
    if len(rules) == 1:
        return rules[0]

    class AnyRule(optuna.pruners.BasePruner):
        """Prunes where any of the rules would."""

        def prune(self, study: Any, trial: Any) -> bool:
            return any(rule.prune(study, trial) for rule in rules)

    return AnyRule()


def open_study(spec: TuneSpec, out: Path) -> Any:
    """The study in ``out`` (made, or loaded to go on with); ValueError if ``out`` holds a
    study of other settings."""
    try:
        import optuna
    except ImportError as error:
        raise ImportError(f"robotkit tune needs optuna: {OPTUNA_HINT}") from error
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out.mkdir(parents=True, exist_ok=True)
    study = optuna.create_study(
        study_name="robotkit",
        storage=f"sqlite:///{out / STUDY_FILE}",
        load_if_exists=True,
        direction="maximize",
        sampler=optuna.samplers.TPESampler(seed=spec.seed),
        pruner=_pruner(spec),
    )
    identity = json.loads(json.dumps(spec.identity()))
    recorded = study.user_attrs.get("settings")
    if recorded is None:
        study.set_user_attr("settings", identity)
    elif recorded != identity:
        raise ValueError(
            f"{out} holds a study of other settings ({_difference(recorded, identity)}); "
            "give the same ones to go on with it, or another --out"
        )
    _enqueue_cut_short(study)
    return study


def _difference(recorded: Mapping[str, Any], given: Mapping[str, Any]) -> str:
    keys = [key for key in given if recorded.get(key) != given[key]]
    return ", ".join(f"{key} {recorded.get(key)} there, {given[key]} given" for key in keys)


def _enqueue_cut_short(study: Any) -> None:
    """A trial cut short (Ctrl-C, or a tuner that died and left it running) is suggested
    again first, once: it resumes its run. One whose process still runs is refused."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    settled = {
        trial.user_attrs.get("run_dir")
        for trial in trials
        if trial.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.WAITING)
    }
    for trial in trials:
        run_dir = trial.user_attrs.get("run_dir")
        cut_short = trial.state == TrialState.RUNNING or (
            trial.state == TrialState.FAIL and trial.user_attrs.get("interrupted")
        )
        if not cut_short or run_dir in settled:
            continue
        pid = trial.user_attrs.get("pid")
        if trial.state == TrialState.RUNNING and pid is not None and _alive(pid):
            raise ValueError(
                f"trial {trial.number}'s training (pid {pid}, {run_dir}) still runs: let it "
                "finish or stop it before going on with the study"
            )
        study.enqueue_trial(trial.params, user_attrs={"run_dir": run_dir})
        settled.add(run_dir)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_study(spec: TuneSpec, out: Path, say: Callable[[str], None], jobs: int = 1) -> Any:
    """Run the study's remaining trials (``spec.trials`` in all, finished and pruned ones
    counted); the study. A Ctrl-C stops every running trial (each saves its checkpoint)
    and is raised again."""
    import optuna

    study = open_study(spec, out)
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    done = len(study.get_trials(deepcopy=False, states=finished))
    remaining = spec.trials - done
    if remaining <= 0:
        say(f"the study in {out} has its {spec.trials} trials")
        return study
    say(f"{done} of {spec.trials} trials done; running {remaining} into {out}")
    live = LiveTrials()

    def objective(trial: Any) -> float:
        return run_trial(spec, trial, out, say, live)

    def interrupt(signum: int, frame: Any) -> None:
        # the trials have sessions of their own: pass the Ctrl-C on before the threads
        # that follow them are waited for (Optuna's pool waits for them on the way out)
        live.signal_all()
        raise KeyboardInterrupt

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, interrupt) if in_main else None
    try:
        study.optimize(objective, n_trials=remaining, n_jobs=jobs, catch=(RuntimeError,))
    except KeyboardInterrupt:
        live.stop_all()
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if live.stopping.is_set():  # a trial thread saw the stop first
        raise KeyboardInterrupt
    return study


def study_table(study: Any) -> list[str]:
    """The trials as a Markdown table, best first, and the best trial's settings."""
    import optuna

    trials = study.get_trials(deepcopy=False)
    names = sorted({name for trial in trials for name in trial.params})
    lines = [
        "| trial | state | value | last step | " + " | ".join(names) + " | run |",
        "|---|---|---|---|" + "---|" * len(names) + "---|",
    ]

    def order(trial: Any) -> tuple[int, float]:
        complete = trial.state == optuna.trial.TrialState.COMPLETE
        return (0 if complete else 1, -(trial.value if complete else -math.inf))

    for trial in sorted(trials, key=order):
        value = "—" if trial.value is None else f"{trial.value:,.1f}"
        steps = max(trial.intermediate_values, default=0)
        cells = [_shown(trial.params.get(name, "—")) for name in names]
        lines.append(
            f"| {trial.number} | {trial.state.name.lower()} | {value} | {steps:,} | "
            + " | ".join(cells)
            + f" | {trial.user_attrs.get('run_dir', '—')} |"
        )
    return lines


def _shown(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


__all__ = ["Param", "TuneSpec", "run_study", "study_table", "trial_folder", "trial_value"]
