"""Real-time scheduling of the control loop (``robotkit.realtime``, ``--control-priority``)."""

from __future__ import annotations

import dataclasses
import os
import resource
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from broker import Mosquitto
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.realtime import check_priority, realtime, scheduling_policy

LINUX_RR = hasattr(os, "SCHED_RR") and hasattr(os, "sched_setscheduler")


def _may_use_realtime() -> bool:
    if not LINUX_RR:
        return False
    try:
        with realtime(1):
            return True
    except OSError:
        return False


needs_realtime = pytest.mark.skipif(
    not _may_use_realtime(), reason="this host refuses SCHED_RR (not root, no rtprio limit)"
)


def test_priorities_outside_1_to_99_are_refused() -> None:
    check_priority(0)
    check_priority(99)
    for bad in (-1, 100):
        with pytest.raises(ValueError, match="a real-time priority is 1-99"):
            check_priority(bad)


@needs_realtime
def test_realtime_raises_the_thread_and_restores_it() -> None:
    before = scheduling_policy()
    with realtime(10):
        assert scheduling_policy() == "SCHED_RR"
        assert os.sched_getparam(0).sched_priority == 10
    assert scheduling_policy() == before


@needs_realtime
def test_training_runs_the_control_loop_realtime_and_the_learner_ordinary(tmp_path: Path) -> None:
    """The loop's thread is SCHED_RR at the asked priority for every step, the learner
    thread (started from it, so it inherited RR) ordinary; both as before once it ends."""
    pytest.importorskip("torch")
    from robotkit.train import loop
    from robotkit.train.callbacks import Callback
    from robotkit.train.config import TrainConfig

    seen: list[tuple[str, int]] = []

    class Watch(Callback):
        def on_step(self, trainer: loop.Trainer) -> None:
            learner = trainer.learner
            assert learner is not None
            tid = learner._thread.native_id
            assert tid is not None
            seen.append((scheduling_policy(), os.sched_getscheduler(tid)))

    config = TrainConfig(
        algo="td3", steps=120, warmup_steps=60, batch_size=16, hidden=(16, 16),
        eval_interval=120, eval_episodes=1, buffer_size=500, learner="thread",
        control_priority=7,
    )  # fmt: skip
    before = scheduling_policy()
    loop.train(config, tmp_path / "run", callbacks=[Watch()])
    assert len(seen) == 120
    assert {control for control, _ in seen} == {"SCHED_RR"}
    assert {learner for _, learner in seen} == {os.SCHED_OTHER}
    assert scheduling_policy() == before
    recorded = (tmp_path / "run" / "config.json").read_text()
    assert '"control_priority": 7' in recorded


SETPRIV = shutil.which("setpriv")


@pytest.mark.skipif(
    not LINUX_RR or SETPRIV is None or os.geteuid() != 0,
    reason="drops root's CAP_SYS_NICE with setpriv: needs Linux, setpriv and root",
)
def test_a_refused_priority_is_one_clear_error_and_keeps_no_run(tmp_path: Path) -> None:
    """Without root or an rtprio limit the OS refuses SCHED_RR: train says why in one line,
    and the fresh run folder it had made is gone (a retry is not blocked)."""
    pytest.importorskip("torch")
    run = tmp_path / "run"
    script = textwrap.dedent(
        f"""
        import sys
        from click.testing import CliRunner
        from robotkit.cli import main
        result = CliRunner().invoke(main, ["train", "pendulum", "--steps", "50", "--quiet",
            "--warmup-steps", "10", "--run-dir", {str(run)!r}, "--control-priority", "10",
            "--learner", "thread"])
        print(result.output)
        sys.exit(result.exit_code)
        """
    )

    assert SETPRIV is not None
    # without CAP_SYS_NICE (root's is dropped from the bounding set) and an rtprio limit of 0
    unprivileged = [SETPRIV, "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]
    done = subprocess.run(
        [*unprivileged, sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)),
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert "the OS refused real-time priority 10 (SCHED_RR)" in done.stdout, done.stdout
    assert "rtprio" in done.stdout
    assert not run.exists()


def test_control_priority_outside_0_to_99_is_refused() -> None:
    result = CliRunner().invoke(main, ["train", "pendulum", "--control-priority", "120"])
    assert result.exit_code == 2
    assert "--control-priority" in result.output and "0<=x<=99" in result.output


def test_the_config_refuses_a_bad_priority() -> None:
    pytest.importorskip("torch")
    from robotkit.train.config import TrainConfig

    with pytest.raises(ValueError, match="a real-time priority is 1-99"):
        dataclasses.replace(TrainConfig(), control_priority=-3).validate()


@pytest.mark.broker
@needs_realtime
def test_sim_device_serves_under_the_asked_priority(mosquitto: Mosquitto) -> None:
    """``sim-device --priority``: the served twin's threads (its serving loop and the MQTT
    client's network thread, started after the priority was raised) run under SCHED_RR, as
    a board's own core keeps its timer. (Threads native libraries start at import, before
    the command runs, stay as they were.)"""
    process = subprocess.Popen(
        [sys.executable, "-m", "robotkit", "sim-device", "pendulum", "--mqtt", mosquitto.url(),
         "--lockstep", "--priority", "5"],
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert process.stderr is not None
        while not (line := process.stderr.readline()).startswith("serving "):
            assert line, "sim-device exited before serving"
        threads = [int(task.name) for task in Path(f"/proc/{process.pid}/task").iterdir()]
        realtime_threads = [tid for tid in threads if os.sched_getscheduler(tid) == os.SCHED_RR]
        assert process.pid in realtime_threads and len(realtime_threads) >= 2, threads
        assert os.sched_getparam(process.pid).sched_priority == 5
    finally:
        process.terminate()
        process.communicate(timeout=30)


def test_control_priority_with_inline_updates_is_refused() -> None:
    """Inline, the gradient updates would run in the real-time thread and hold a core."""
    pytest.importorskip("torch")
    from robotkit.train.config import TrainConfig

    with pytest.raises(ValueError, match="use --learner thread"):
        TrainConfig(control_priority=10).validate()  # the twin: auto is inline
    TrainConfig(control_priority=10, learner="thread").validate()
    TrainConfig(control_priority=10, device="mqtt://127.0.0.1/p-01").validate()  # auto: thread
