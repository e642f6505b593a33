"""The training loop, run directories, checkpoints and the CLI, on tiny budgets."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402

from robotkit.agents.encoder import GRUEncoder  # noqa: E402
from robotkit.agents.registry import ALGORITHMS  # noqa: E402
from robotkit.cli import main  # noqa: E402
from robotkit.cli.progress import describe  # noqa: E402
from robotkit.train import loop  # noqa: E402
from robotkit.train.callbacks import Callback, DeviceFault, TensorBoardLogger  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402
from robotkit.train.replay import ReplayBuffer  # noqa: E402
from robotkit.train.rundir import (  # noqa: E402
    METRIC_FIELDS,
    RunDir,
    load_policy,
)


def tiny(algo: str, **changes: object) -> TrainConfig:
    base = TrainConfig(
        algo=algo,
        steps=300,
        warmup_steps=100,
        batch_size=32,
        hidden=(32, 32),
        eval_interval=150,
        eval_episodes=1,
        checkpoint_interval=150,
        buffer_size=2_000,
        target_update_interval=50,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny run of every algorithm (shared by the tests below)."""
    root = tmp_path_factory.mktemp("runs")
    runs = {}
    for algo in ALGORITHMS:
        result = loop.train(tiny(algo), root / algo)
        assert result.steps == 300
        runs[algo] = root / algo
    return runs


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_every_algorithm_trains_a_tiny_budget(trained: dict[str, Path], algo: str) -> None:
    run = RunDir.open(trained[algo])
    assert run.config.algo == algo
    rows = run.read_metrics()
    evals = [r for r in rows if not math.isnan(r["eval_mean"])]
    assert [r["steps"] for r in evals] == [150, 300]
    assert all(math.isfinite(r["eval_mean"]) for r in evals)
    header = run.metrics_path.read_text().splitlines()[0].split(",")
    assert tuple(header) == METRIC_FIELDS
    checkpoint = run.checkpoint_path("latest")
    assert checkpoint.name == "step_000000300"
    state = json.loads((checkpoint / "state.json").read_text())
    assert state["step"] == 300
    policy = load_policy(trained[algo])
    assert policy.algo == algo
    out = policy(torch.zeros(1, 6), *policy.initial_state(1))
    assert out[0].shape == (1, policy.action_dim)
    assert policy.metadata()["run_dir"] == algo


@pytest.mark.parametrize("algo", ["r-td3", "ra-td3", "r-dqn"])
def test_encoder_is_unchanged_by_training(trained: dict[str, Path], algo: str) -> None:
    run = RunDir.open(trained[algo])
    artefact = json.loads((run.path / "encoder.json").read_text())
    fresh = GRUEncoder.load(run.path)
    assert fresh.content_hash() == artefact["sha256"]
    # the encoder that acted after 300 steps of training is the saved one
    policy = load_policy(run.path)
    assert isinstance(policy.encoder, GRUEncoder)
    assert policy.encoder.content_hash() == artefact["sha256"]
    assert policy.metadata()["encoder_hash"] == artefact["sha256"]
    # and it is the GRU a fresh run with the same seed would build
    from robotkit.agents.policy import build_encoder
    from robotkit.robots import get_robot

    rebuilt = build_encoder(run.config, get_robot("pendulum"))
    assert isinstance(rebuilt, GRUEncoder)
    assert rebuilt.content_hash() == artefact["sha256"]


@pytest.mark.parametrize("algo", ["r-td3", "ra-td3", "stack-td3"])
def test_cached_features_equal_features_recomputed_from_the_episode(
    trained: dict[str, Path], algo: str
) -> None:
    run = RunDir.open(trained[algo])
    policy = load_policy(run.path)
    replay = ReplayBuffer(run.config.buffer_size, policy.encoder.feature_dim, policy.action_dim)
    replay.load(run.checkpoint_path() / "replay")
    # 300 steps < one 500-step episode: rows 0..300 are one episode, row 300 pending
    assert replay.size == 301 and replay.valid[:300].all() and not replay.valid[300]
    # the normalised observation: first in a GRU feature, last (newest) in a stack
    columns = slice(-6, None) if algo == "stack-td3" else slice(0, 6)
    observations = torch.from_numpy(replay.features[:301, columns].copy())
    actions = torch.from_numpy(replay.actions[:301].copy())
    state = policy.encoder.initial_state(1)
    for t in range(301):
        if t:
            state = policy.encoder.observe_action(state, actions[t - 1 : t])
        with torch.inference_mode():
            feature, state = policy.encoder(observations[t : t + 1], state)
        # the loop encodes in numpy, the policy with nn.GRU: equal to float32 rounding
        cached = torch.from_numpy(replay.features[t])
        torch.testing.assert_close(feature[0], cached, rtol=0, atol=1e-5, msg=f"row {t}")


def test_a_silent_device_is_ridden_through(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A device silent at step 123 and back when reopened: the run goes on to its end, the
    interrupted episode's transitions stay in replay (none bootstrapped across the gap),
    and faults.csv says what happened."""
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from robotkit.devices import DeviceTimeout

    real_make_env = loop.make_env
    opened: list[int] = []
    silences = [1]

    class SilentOnce:
        def __init__(self, env):  # type: ignore[no-untyped-def]
            self.env, self.steps = env, 0
            opened.append(1)

        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            return getattr(self.env, name)

        def step(self, action):  # type: ignore[no-untyped-def]
            self.steps += 1
            if self.steps == 123 and silences:
                silences.pop()
                raise DeviceTimeout("no observation for 0.5 s")
            return self.env.step(action)

    class FaultsSeen(Callback):
        def __init__(self) -> None:
            self.faults: list[DeviceFault] = []

        def on_fault(self, trainer: loop.Trainer, fault: DeviceFault) -> bool | None:
            self.faults.append(fault)
            return None

    monkeypatch.setattr(loop, "make_env", lambda config: SilentOnce(real_make_env(config)))
    config = TrainConfig(
        algo="td3", steps=700, warmup_steps=100, batch_size=32, hidden=(32, 32),
        eval_interval=10_000, device_patience_s=30.0,
    )  # fmt: skip
    seen, shown = FaultsSeen(), []
    board = TensorBoardLogger(tmp_path / "tb")
    trainer = loop.Trainer(
        config,
        tmp_path / "run",
        callbacks=[seen, board],
        progress=shown.append,
        progress_interval_s=0,
    )
    result = trainer.run_training()
    assert result.steps == 700
    # the fault reaches the callbacks, the metrics and the progress line
    (fault,) = seen.faults
    assert (fault.step, fault.during, fault.interrupted_steps, fault.faults) == (
        122, "episode", 122, 1
    )  # fmt: skip
    assert 0 < fault.downtime_s == fault.total_downtime_s < 30.0 and fault.tries == 1
    metrics = RunDir.open(tmp_path / "run").read_metrics()
    (fault_row,) = [row for row in metrics if row["device_faults"] > 0]
    assert fault_row["steps"] == 122 and fault_row["interrupted_steps"] == 122
    assert fault_row["downtime_s"] == pytest.approx(fault.downtime_s, rel=1e-3)
    assert [p.faults for p in shown if p.step < 122] == [0, 0]
    assert {p.faults for p in shown if p.step > 122} == {1}
    assert "1 fault ridden through" in describe(shown[-1])
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("device/faults")] == [(122, 1.0)]
    assert [e.value for e in events.Scalars("device/interrupted_steps")] == [122.0]
    assert len(opened) == 3  # the training env, the evaluation env, the reopened one
    replay = trainer.replay
    assert replay.transitions == 700
    assert not replay.valid[122]  # the interrupted episode's last row: its final observation
    assert replay.valid[121] and replay.valid[123]
    rows = (tmp_path / "run" / "faults.csv").read_text().splitlines()
    assert rows[0] == "steps,time_s,downtime_s,tries,outcome,error"
    assert rows[1].startswith("122,") and ",resumed,no observation for 0.5 s" in rows[1]
    episodes = [r for r in RunDir.open(tmp_path / "run").read_metrics() if r["episode_length"] > 0]
    assert [int(r["episode_length"]) for r in episodes] == [500]  # the cut episode: no row


def test_device_timeout_saves_a_checkpoint_and_says_how_to_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from robotkit.devices import DeviceTimeout

    real_make_env = loop.make_env

    class Flaky:
        def __init__(self, env):  # type: ignore[no-untyped-def]
            self.env, self.steps = env, 0

        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            return getattr(self.env, name)

        def step(self, action):  # type: ignore[no-untyped-def]
            self.steps += 1
            if self.steps == 123:
                raise DeviceTimeout("no observation for 0.5 s")
            return self.env.step(action)

    monkeypatch.setattr(loop, "make_env", lambda config: Flaky(real_make_env(config)))
    result = CliRunner().invoke(
        main,
        [
            "train", "pendulum", "--algo", "td3", "--steps", "300", "--warmup-steps", "100",
            "--batch-size", "32", "--hidden", "32,32", "--eval-interval", "1000",
            "--run-dir", str(tmp_path / "run"), "--quiet", "--device-patience", "0",
        ],
    )  # fmt: skip
    assert result.exit_code == 1
    message = result.output.strip()
    assert len(message.splitlines()) == 1
    assert "went silent at step 122" in message
    assert "not back within --device-patience 0 s" in message
    assert f"--run-dir {tmp_path / 'run'} --resume" in message
    assert RunDir.open(tmp_path / "run").checkpoint_path().name == "step_000000122"

    monkeypatch.setattr(loop, "make_env", real_make_env)
    resumed = CliRunner().invoke(
        main,
        ["train", "pendulum", "--run-dir", str(tmp_path / "run"), "--resume", "--quiet"],
    )
    assert resumed.exit_code == 0, resumed.output
    assert "300 steps" in resumed.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "r-dqn", "--discrete"], None),
        (["--discrete", "--algo", "td3"], "td3 needs continuous actions"),
        (["--batch-size", "0"], "Invalid value for '--batch-size'"),
        (["--hidden", "256,x"], "expected comma-separated widths"),
        (["--algo", "ppo"], "Invalid value for '--algo'"),
        (["--resume"], "--resume needs --run-dir"),
    ],
)
def test_cli_option_errors(tmp_path: Path, args: list[str], message: str | None) -> None:
    if message is None:  # a valid combination: prove it starts, with a one-step budget
        args = [*args, "--steps", "1", "--warmup-steps", "1", "--eval-interval", "5"]
    run_dir = [] if "--resume" in args else ["--run-dir", str(tmp_path / "r")]
    result = CliRunner().invoke(main, ["train", "pendulum", *args, *run_dir, "--quiet"])
    if message is None:
        assert result.exit_code == 0, result.output
        assert RunDir.open(tmp_path / "r").config.algo == "r-dqn"
        return
    assert result.exit_code != 0
    assert message in result.output
    assert "Traceback" not in result.output


def test_run_directory_errors(trained: dict[str, Path], tmp_path: Path) -> None:
    runner = CliRunner()
    other = runner.invoke(
        main, ["train", "pendulum", "--algo", "td3", "--run-dir", str(trained["sac"]), "--resume"]
    )
    assert other.exit_code == 1
    assert "is a pendulum sac run, not pendulum td3" in other.output
    assert len(other.output.strip().splitlines()) == 1
    taken = runner.invoke(
        main, ["train", "pendulum", "--algo", "sac", "--run-dir", str(trained["sac"]), "--quiet"]
    )
    assert "already holds a run" in taken.output
    (tmp_path / "junk").mkdir()
    notrun = runner.invoke(
        main, ["train", "pendulum", "--run-dir", str(tmp_path / "junk"), "--resume"]
    )
    assert "is not a robotkit run directory" in notrun.output
    changed = runner.invoke(
        main, ["train", "pendulum", "--run-dir", str(trained["sac"]), "--resume", "--stack-k", "3"]
    )
    assert "cannot change on --resume" in changed.output
    with pytest.raises(ValueError, match="not a robotkit run directory"):
        load_policy(tmp_path / "junk")


def test_plot_draws_several_runs(trained: dict[str, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "curves.png"
    result = CliRunner().invoke(
        main, ["plot", str(trained["td3"]), str(trained["r-td3"]), "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = CliRunner().invoke(main, ["plot", str(tmp_path), "-o", str(out)])
    assert bad.exit_code == 1 and "not a robotkit run directory" in bad.output
    fresh = RunDir.create(tmp_path / "fresh", tiny("td3").resolved())  # no rows yet
    empty = CliRunner().invoke(main, ["plot", str(fresh.path), "-o", str(tmp_path / "e.png")])
    assert empty.exit_code == 1 and "recorded no rows yet" in empty.output
    assert not (tmp_path / "e.png").exists()


def test_seed_replay_starts_from_another_runs_transitions(
    trained: dict[str, Path], tmp_path: Path
) -> None:
    config = tiny("r-td3", steps=20, warmup_steps=0, seed=7, seed_replay=str(trained["r-td3"]))
    trainer = loop.Trainer(config, tmp_path / "seeded")
    assert trainer.replay.transitions == 300
    source_hash = GRUEncoder.load(trained["r-td3"]).content_hash()
    assert GRUEncoder.load(tmp_path / "seeded").content_hash() == source_hash
    with pytest.raises(ValueError, match="stores other features"):
        loop.Trainer(tiny("td3", seed_replay=str(trained["r-td3"])), tmp_path / "other")
    # the failed run left nothing to block a retry with the right source
    assert not (tmp_path / "other").exists()
    retry = loop.Trainer(tiny("td3", seed_replay=str(trained["td3"])), tmp_path / "other")
    assert retry.replay.transitions == 300


def test_evaluation_is_deterministic_and_separately_seeded(trained: dict[str, Path]) -> None:
    policy = load_policy(trained["td3"])
    config = RunDir.open(trained["td3"]).config
    env = loop.make_env(config)
    try:
        a = loop.evaluate(policy, env, 2, seed=5)
        b = loop.evaluate(policy, env, 2, seed=5)
    finally:
        env.close()
    assert a[2] == b[2]
    assert np.isfinite(a[0])


def test_the_best_evaluated_policy_is_kept_and_loads(trained: dict[str, Path]) -> None:
    run = RunDir.open(trained["td3"])
    evals = [
        (r["steps"], r["eval_mean"]) for r in run.read_metrics() if r["eval_mean"] == r["eval_mean"]
    ]
    best_step, best_mean = max(evals, key=lambda pair: pair[1])
    assert run.best_eval() == (int(best_step), pytest.approx(best_mean))
    # it survived the later checkpoints' clean-up, beside the latest one
    assert run.checkpoint_path("best").name == f"best_step_{int(best_step):09d}"
    assert run.checkpoint_path("latest").name == "step_000000300"
    # the kept weights are the evaluated ones: evaluating them again gives the same mean
    policy = load_policy(trained["td3"], "best")
    env = loop.make_env(run.config)
    try:
        mean, _, _ = loop.evaluate(policy, env, 1, run.config.seed + loop.EVAL_SEED_OFFSET)
    finally:
        env.close()
    assert mean == pytest.approx(best_mean, rel=1e-6)
    shown = CliRunner().invoke(
        main, ["eval", str(trained["td3"]), "--checkpoint", "best", "--episodes", "1"]
    )
    assert shown.exit_code == 0, shown.output


def test_a_better_evaluation_replaces_the_best_policy_and_keeps_latest(tmp_path: Path) -> None:
    config = tiny("td3").resolved()
    run = RunDir.create(tmp_path / "run", config)
    policy = run.build_policy()
    run.save_checkpoint(10, policy, {}, {"step": 10}, lambda folder: folder.mkdir())
    run.save_best_policy(10, policy, -5.0, 1.0)
    run.save_best_policy(20, policy, -3.0, 1.0)
    names = sorted(p.name for p in run.checkpoints.iterdir() if p.is_dir())
    assert names == ["best_step_000000020", "step_000000010"]
    run.save_checkpoint(30, policy, {}, {"step": 30}, lambda folder: folder.mkdir())
    names = sorted(p.name for p in run.checkpoints.iterdir() if p.is_dir())
    assert names == ["best_step_000000020", "step_000000010", "step_000000030"]  # newest two
    run.save_checkpoint(40, policy, {}, {"step": 40}, lambda folder: folder.mkdir())
    names = sorted(p.name for p in run.checkpoints.iterdir() if p.is_dir())
    assert names == ["best_step_000000020", "step_000000030", "step_000000040"]
    assert run.best_eval() == (20, -3.0)
    with pytest.raises(ValueError, match="no best policy yet: no evaluation has run"):
        RunDir.create(tmp_path / "fresh", config).checkpoint_path("best")


def test_bfloat16_products_train_and_are_recorded(tmp_path: Path) -> None:
    result = loop.train(tiny("r-td3", matmul_precision="bfloat16"), tmp_path / "bf16")
    assert result.steps == 300 and math.isfinite(result.last_eval_mean)
    assert RunDir.open(tmp_path / "bf16").config.matmul_precision == "bfloat16"
    with pytest.raises(ValueError, match="matmul-precision must be one of"):
        tiny("td3", matmul_precision="float16").resolved()
    with pytest.raises(ValueError, match="implemented for the TD3 family"):
        tiny("sac", matmul_precision="bfloat16").resolved()


def test_resume_accepts_the_run_s_own_options(trained: dict[str, Path], tmp_path: Path) -> None:
    """The command line that started a run, with --resume added, resumes it; an option whose
    value differs from the run's is refused and the run's value named."""
    run_dir = tmp_path / "td3"
    shutil.copytree(trained["td3"], run_dir)
    runner = CliRunner()
    same = ["--batch-size", "32", "--hidden", "32,32", "--seed", "0", "--warmup-steps", "100"]
    start = ["train", "pendulum", "--algo", "td3", *same, "--run-dir", str(run_dir)]
    resumed = runner.invoke(main, [*start, "--resume", "--steps", "360", "--quiet"])
    assert resumed.exit_code == 0, resumed.output
    assert _checkpoint_step(run_dir) == 360
    other = ["train", "pendulum", "--batch-size", "64", "--hidden", "32,32"]
    changed = runner.invoke(main, [*other, "--run-dir", str(run_dir), "--resume", "--steps", "400"])
    assert changed.exit_code == 1
    assert "--batch-size cannot change on --resume (the run has batch_size=32;" in changed.output
    assert _checkpoint_step(run_dir) == 360  # nothing ran


def _checkpoint_step(run_dir: Path) -> int:
    latest = RunDir.open(run_dir).checkpoint_path("latest")
    return int(json.loads((latest / "state.json").read_text())["step"])


def test_n_step_reaches_the_replay_and_the_run_record(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        main,
        ["train", "pendulum", "--algo", "td3", "--steps", "300", "--warmup-steps", "100",
         "--batch-size", "32", "--hidden", "16,16", "--eval-interval", "1000", "--n-step", "3",
         "--gamma", "0.95", "--run-dir", str(tmp_path / "run"), "--quiet"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    run = RunDir.open(tmp_path / "run")
    assert (run.config.n_step, run.config.gamma) == (3, 0.95)
    trainer = loop.Trainer(run.config, tmp_path / "run", resume=True)
    assert (trainer.replay.n_step, trainer.replay.gamma) == (3, 0.95)
    dones = trainer.replay.sample(64, np.random.default_rng(0)).dones.numpy()
    assert np.isclose(dones, 1 - 0.95**2).mean() > 0.9  # 3-step spans: γ³ at the bootstrap


def test_updates_per_step_makes_that_many_updates_each_step(tmp_path: Path) -> None:
    """Steps 100 to 300 at 3 updates a step: 3 x 201 updates (the warm-up's last step
    updates too), inline and on the learner thread alike, as the config plans them."""
    for learner in ("inline", "thread"):
        config = TrainConfig(
            algo="td3", steps=300, warmup_steps=100, batch_size=32, hidden=(16, 16),
            eval_interval=10_000, updates_per_step=3, learner=learner,
        )  # fmt: skip
        trainer = loop.Trainer(config, tmp_path / learner)
        trainer.run_training()
        assert trainer.agent.updates == 3 * 201, learner
    assert config.resolved().planned_updates() == 3 * 201
    every_ten = dataclasses.replace(config, update_every=10, warmup_steps=95).resolved()
    assert every_ten.planned_updates() == 3 * len(range(100, 301, 10))
