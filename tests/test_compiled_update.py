"""``--compile``: the TD3 update compiled by torch.compile equals the eager one."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402

from robotkit.agents.exploration import make_noise  # noqa: E402
from robotkit.agents.fast import compiled as compiled_module  # noqa: E402
from robotkit.agents.fast.compiled import CompileProbe  # noqa: E402
from robotkit.agents.fast.td3 import TD3  # noqa: E402
from robotkit.agents.policy import build_policy  # noqa: E402
from robotkit.cli import main  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402
from robotkit.train.loop import make_agent  # noqa: E402
from robotkit.train.replay import Batch  # noqa: E402
from robotkit.train.rundir import RunDir  # noqa: E402

ROWS = 64


def _agent(algo: str, precision: str, compile_update: bool | None, hidden: tuple[int, ...]) -> TD3:
    """``compile_update=None``: the probe of ``--compile`` auto, whatever the machine."""
    config = TrainConfig(
        algo=algo, hidden=hidden, matmul_precision=precision, compile_update=bool(compile_update)
    ).resolved()
    config = dataclasses.replace(config, compile_update=compile_update)
    torch.manual_seed(0)
    agent = make_agent(config, build_policy(config), np.random.default_rng(0))
    assert isinstance(agent, TD3)
    return agent


def _batch_of(rows: int, feature_dim: int, seed: int) -> Batch:
    generator = torch.Generator().manual_seed(seed)
    features = torch.randn(rows, feature_dim, generator=generator)
    actions = torch.rand(rows, 1, generator=generator) * 2 - 1
    rewards = torch.randn(rows, 1, generator=generator)
    dones = (torch.rand(rows, 1, generator=generator) < 0.1).float()
    next_features = torch.randn(rows, feature_dim, generator=generator)
    return Batch(features, actions, rewards, next_features, dones)


def _batches(feature_dim: int, count: int) -> list[Batch]:
    return [_batch_of(ROWS, feature_dim, seed) for seed in range(7, 7 + count)]


def _state(agent: TD3) -> list[torch.Tensor]:
    tensors = [
        p.detach().clone() for part in ("actor", "critic") for p in agent.parts[part].parameters()
    ]
    tensors += [p.detach().clone() for p in agent.target_critic.parameters()]
    tensors += [s.clone() for s in agent.tensors.critic_adam.exp_avg_sqs]
    return tensors


@pytest.mark.parametrize(
    ("algo", "precision"),
    [("td3", "float32"), ("r-td3", "bfloat16")],  # r-td3 bf16: a low-precision first layer too
)
def test_the_compiled_update_equals_the_eager_one(algo: str, precision: str) -> None:
    eager = _agent(algo, precision, False, (64, 64))
    compiled = _agent(algo, precision, True, (64, 64))
    start = _state(eager)
    assert all(torch.equal(a, b) for a, b in zip(start, _state(compiled), strict=True))
    batches = _batches(eager.policy.encoder.feature_dim, 6)  # three actor steps
    losses = []
    for agent in (eager, compiled):
        torch.manual_seed(3)  # the target-smoothing noise
        for step, batch in enumerate(batches):
            agent.update(batch, step)
        losses.append(agent.pop_losses())
    # Adam steps by lr·m/(√v + ε): a gradient near zero whose rounding differs between the
    # fused and the eager arithmetic can move its parameter by a fair part of lr (3e-4);
    # seen once in 8,576 at 2e-5 (r-td3, bfloat16). tests/test_reference.py explains more.
    for mine, theirs in zip(_state(compiled), _state(eager), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-4, atol=5e-5)
    assert losses[0] == pytest.approx(losses[1], rel=1e-4)
    assert not any(torch.equal(a, b) for a, b in zip(start, _state(eager), strict=True))
    assert float(compiled.tensors.critic_adam.step) == 6.0
    assert float(compiled.tensors.actor_adam.step) == 3.0
    # the compiled graph updated the actor where acting reads it (in place)
    feature = batches[0].features[:1]
    # noise of std 0: explore is then the actor itself (the agent drew its noise at build)
    compiled.exploration = make_noise("gaussian", 0.0, 1, np.random.default_rng(0), 500)
    np.testing.assert_allclose(
        compiled.explore(feature, 0), compiled.actor(feature)[0].detach().numpy(), atol=1e-6
    )


def test_calls_that_skip_the_guards_fall_back_to_them_for_a_new_layout() -> None:
    """After the first calls the compiled step skips its guards; a batch of another size and
    the new tensors of a loaded checkpoint must still go through them (and recompile)."""
    eager = _agent("td3", "float32", False, (32, 32))
    compiled = _agent("td3", "float32", True, (32, 32))
    feature_dim = eager.policy.encoder.feature_dim
    same_size = [_batch_of(ROWS, feature_dim, seed) for seed in range(4)]
    other_size = [_batch_of(24, feature_dim, seed) for seed in range(4, 6)]
    for agent in (eager, compiled):
        torch.manual_seed(5)
        for step, batch in enumerate(same_size + other_size):
            agent.update(batch, step)
    # Adam steps by lr·m/(√v + ε): a gradient near zero whose rounding differs between the
    # fused and the eager arithmetic can move its parameter by a fair part of lr (3e-4);
    # seen once in 8,576 at 2e-5 (r-td3, bfloat16). tests/test_reference.py explains more.
    for mine, theirs in zip(_state(compiled), _state(eager), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-4, atol=5e-5)
    # a checkpoint of another agent, loaded: new optimiser state tensors, other weights
    donor = _agent("td3", "float32", False, (32, 32))
    torch.manual_seed(6)
    for step, batch in enumerate(same_size):  # past Adam's first steps, which move each
        donor.update(batch, step)  # weight by ±lr, so that rounding flips show most there
    for agent in (eager, compiled):
        agent.load_state_dict(donor.state_dict())
        torch.manual_seed(8)
        for step, batch in enumerate(same_size[:2]):
            agent.update(batch, step)
    # graphs run on the tensors of before the load would differ by the weights' whole
    # difference (~0.1)
    # Adam steps by lr·m/(√v + ε): a gradient near zero whose rounding differs between the
    # fused and the eager arithmetic can move its parameter by a fair part of lr (3e-4);
    # seen once in 8,576 at 2e-5 (r-td3, bfloat16). tests/test_reference.py explains more.
    for mine, theirs in zip(_state(compiled), _state(eager), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-4, atol=5e-5)


def test_compiling_without_a_compiler_gives_a_one_line_error(tmp_path: Path) -> None:
    """In a fresh process (inductor caches what it finds) with no C++ compiler to find."""
    env = {**os.environ, "CXX": "/nonexistent/c++"}
    env["TORCHINDUCTOR_CACHE_DIR"] = str(tmp_path / "inductor")  # nothing compiled before
    args = [sys.executable, "-m", "robotkit", "train", "pendulum", "--algo", "td3", "--compile"]
    args += ["--steps", "100", "--warmup-steps", "40", "--batch-size", "32", "--hidden", "32,32"]
    args += ["--checkpoint-interval", "20", "--run-dir", str(tmp_path / "run"), "--quiet"]
    result = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 1, result.stderr
    message = result.stderr.strip()
    assert message.startswith("Error: --compile: torch.compile could not compile"), message
    assert "needs a working C++ compiler" in message
    assert len(message.splitlines()) == 1 and "Traceback" not in message
    # what was recorded before the first update (at step 40) stays, and resumes uncompiled
    assert RunDir.open(tmp_path / "run").checkpoint_path().name == "step_000000020"
    resume = [sys.executable, "-m", "robotkit", "train", "pendulum", "--resume", "--quiet"]
    resume += ["--run-dir", str(tmp_path / "run")]
    resumed = subprocess.run(resume, capture_output=True, text=True, env=env, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert RunDir.open(tmp_path / "run").checkpoint_path().name == "step_000000100"


def test_train_cli_compile(tmp_path: Path) -> None:
    args = ["train", "pendulum", "--algo", "td3", "--steps", "120", "--warmup-steps", "60"]
    args += ["--batch-size", str(ROWS), "--hidden", "64,64", "--eval-interval", "60"]
    args += ["--eval-episodes", "1", "--checkpoint-interval", "60"]
    run_dir = ["--run-dir", str(tmp_path / "run")]
    result = CliRunner().invoke(main, [*args, *run_dir, "--compile"])
    assert result.exit_code == 0, result.output
    assert "--compile: the first updates compile" in result.output
    run = RunDir.open(tmp_path / "run")
    assert run.config.compile_update
    # compiling does not shape the run: a resume may switch it off
    more = ["train", "pendulum", "--steps", "180", *run_dir, "--resume", "--no-compile", "--quiet"]
    resumed = CliRunner().invoke(main, more)
    assert resumed.exit_code == 0, resumed.output
    assert not RunDir.open(tmp_path / "run").config.compile_update
    refused = CliRunner().invoke(
        main, ["train", "pendulum", "--algo", "sac", "--compile", "--run-dir", str(tmp_path / "s")]
    )
    assert refused.exit_code != 0
    assert "implemented for the TD3 family" in refused.output
    assert len(refused.output.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()


def _probe_with(eager_ms: tuple[float, float], compiled_ms: tuple[float, float]) -> CompileProbe:
    """A probe fed alternating critic-only and critic-and-actor updates of these times."""
    probe = CompileProbe(policy_delay=2, updates=10)
    decision = None
    for form in (eager_ms, compiled_ms):
        first = form is compiled_ms
        for update in range(12 if first else 10):
            delayed = update % 2 == 1
            seconds = 30.0 if first and update < 2 else form[delayed] / 1e3  # compiles
            assert decision is None
            decision = probe.record(delayed, seconds)
    assert decision is not None
    probe.decision = decision  # type: ignore[attr-defined]
    return probe


@pytest.mark.parametrize(
    ("compiled_ms", "expected"),
    [
        ((4.0, 8.0), True),  # 12 against 14 ms a cycle: 14% faster
        ((5.0, 8.8), False),  # 13.8 against 14: inside the 3% margin, not worth it
        ((6.0, 9.0), False),  # slower
    ],
)
def test_the_probe_keeps_compiled_updates_only_where_they_are_faster(
    compiled_ms: tuple[float, float], expected: bool
) -> None:
    probe = _probe_with((5.0, 9.0), compiled_ms)
    assert probe.decision is expected  # type: ignore[attr-defined]
    # the two compiling calls (30 s each) are not counted; each kind weighs by the delay
    assert probe.cycle_s(probe.eager) == pytest.approx(0.014)
    assert probe.cycle_s(probe.compiled) == pytest.approx(sum(compiled_ms) / 1e3)
    line = probe.summary(expected)
    assert "7.00 ms eager" in line and f"{sum(compiled_ms) / 2:.2f} ms compiled" in line


def test_compile_auto_times_both_forms_in_the_run_and_keeps_one(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(compiled_module, "PROBE_UPDATES", 6)
    probed = _agent("td3", "float32", None, (32, 32))
    eager = _agent("td3", "float32", False, (32, 32))
    batches = _batches(eager.policy.encoder.feature_dim, 20)  # 6 eager, 2 compiling, 6 timed
    with caplog.at_level("INFO", logger="robotkit"):
        for agent in (eager, probed):
            torch.manual_seed(3)
            for step, batch in enumerate(batches):
                agent.update(batch, step)
                assert agent.compiled is (None if agent is probed and step < 13 else agent.compiled)
    assert probed.compiled in (True, False)  # decided at the 14th update
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("--compile auto")]
    assert lines[0].startswith("--compile auto: compiling the update to time it")
    assert "ms eager" in lines[1] and "ms compiled" in lines[1] and len(lines) == 2
    kept = "compiled" if probed.compiled else "eager"
    assert lines[1].endswith(f"the updates run {kept}" + ("" if probed.compiled else
                             " (compiling did not gain here)"))  # fmt: skip
    eager_step = probed._critic_step == probed.steps.critic_step  # bound methods: ==, not is
    assert eager_step is not probed.compiled
    # whichever form ran which update, it is the same training (compiled's tolerance)
    for mine, theirs in zip(_state(probed), _state(eager), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-4, atol=5e-5)
    assert float(probed.tensors.critic_adam.step) == 20.0


PROBE_WITHOUT_A_COMPILER = """
import dataclasses, logging, sys
import numpy as np, torch
from robotkit.agents.fast import compiled
from robotkit.agents.policy import build_policy
from robotkit.train.config import TrainConfig
from robotkit.train.loop import make_agent
from robotkit.train.replay import Batch
logging.basicConfig(stream=sys.stdout, level=logging.INFO, format="%(levelname)s %(message)s")
compiled.PROBE_UPDATES = 2
config = TrainConfig(algo="td3", hidden=(16, 16), compile_update=False).resolved()
config = dataclasses.replace(config, compile_update=None)
agent = make_agent(config, build_policy(config), np.random.default_rng(0))
rows, width = 16, agent.policy.encoder.feature_dim
batch = Batch(torch.randn(rows, width), torch.zeros(rows, 1), torch.randn(rows, 1),
              torch.randn(rows, width), torch.zeros(rows, 1))
for step in range(6):
    agent.update(batch, step)
print("compiled:", agent.compiled, "updates:", agent.updates)
"""


def test_compile_auto_without_a_compiler_warns_and_trains_eagerly(tmp_path: Path) -> None:
    """In a fresh process with no C++ compiler to find, as the --compile error's test."""
    env = {**os.environ, "CXX": "/nonexistent/c++"}
    env["TORCHINDUCTOR_CACHE_DIR"] = str(tmp_path / "inductor")
    result = subprocess.run(
        [sys.executable, "-c", PROBE_WITHOUT_A_COMPILER],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    warning = next(line for line in lines if line.startswith("WARNING"))
    assert "--compile auto: --compile: torch.compile could not compile" in warning
    assert warning.endswith("the updates run eagerly")
    assert lines[-1] == "compiled: False updates: 6"  # the failed update ran eagerly


def test_a_stop_signal_is_held_until_the_compile_is_done() -> None:
    """Ctrl-C or ``kill`` while torch.compile compiles must stop the run after the compile:
    raised inside the compiler, the KeyboardInterrupt was swallowed there and the next
    update failed ("Recompilation triggered with skip_guard_eval_unsafe stance")."""
    import os
    import signal
    import time

    from robotkit.agents.fast.compiled import signals_held

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    finished_inside = False
    try:
        with pytest.raises(KeyboardInterrupt), signals_held():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here: the held one only notes the signal
            finished_inside = True
        assert finished_inside
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_stop_signal_during_compiled_updates_stops_them_as_ctrl_c() -> None:
    """Ctrl-C while compiled updates run (each unguarded after the first) must raise the
    KeyboardInterrupt that stops a run. A handler run inside such a call was a new frame
    to dynamo, which the unguarded stance refused: "Recompilation triggered" instead (one
    ``robotkit train`` in four on a Zen 4 EPYC). The signals land at random points, most of
    them inside a compiled call, where the update spends its time."""
    import signal
    import threading

    agent = _agent("td3", "float32", True, (32, 32))
    batches = _batches(agent.policy.encoder.feature_dim, 4)
    for step, batch in enumerate(batches):  # compiled, guarded once
        agent.update(batch, step)

    def interrupt(signum: int, frame: object) -> None:  # a Python handler, as train's
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = signal.signal(signal.SIGINT, interrupt)
    try:
        for delay_s in (0.011, 0.023, 0.037, 0.051, 0.067):
            timer = threading.Timer(delay_s, signal.raise_signal, (signal.SIGINT,))
            with pytest.raises(KeyboardInterrupt):
                timer.start()
                for step in range(10**6):
                    agent.update(batches[step % 4], step)
            timer.join()
    finally:
        signal.signal(signal.SIGINT, previous)
