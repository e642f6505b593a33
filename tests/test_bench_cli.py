"""``robotkit bench``: lists and runs the benchmarks of a source checkout."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.robots import get_robot

REPO = Path(__file__).resolve().parents[1]


def test_bench_lists_the_benchmarks() -> None:
    result = CliRunner().invoke(main, ["bench"])
    assert result.exit_code == 0, result.output
    names = result.output.split()
    assert {"env-speed", "throughput", "inference", "transport"} <= set(names)


def test_bench_runs_one_and_passes_its_options(capfd: pytest.CaptureFixture[str]) -> None:
    """Everything after NAME goes to the benchmark, --help too (its options, not ours)."""
    result = CliRunner().invoke(main, ["bench", "throughput", "--help"])
    assert result.exit_code == 0, result.output
    assert "--encoder-hidden" in capfd.readouterr().out  # printed by bench/throughput.py
    own = CliRunner().invoke(main, ["bench", "--help"])
    assert own.exit_code == 0
    assert "Run benchmark NAME" in own.output


def test_unknown_bench_is_a_one_line_error() -> None:
    result = CliRunner().invoke(main, ["bench", "warp-drive"])
    assert result.exit_code != 0
    assert "unknown benchmark 'warp-drive'" in result.output


def test_a_failing_bench_reports_its_status() -> None:
    result = CliRunner().invoke(main, ["bench", "env-speed", "--no-such-option"])
    assert result.exit_code != 0
    assert "env-speed exited with status 2" in result.output


def test_update_ab_compares_this_checkout_with_a_git_revision() -> None:
    """The other revision is exported and imported under another package name; a tiny eager
    run shows both versions build, update and get timed (the figures are not checked)."""
    pytest.importorskip("torch")
    if not (REPO / ".git").exists():
        pytest.skip("needs a git checkout")
    bench = [sys.executable, str(REPO / "tools" / "update_ab.py"), "--against", "HEAD"]
    args = ["--eager", "--precision", "float32", "--rounds", "2", "--chunk", "2"]
    result = subprocess.run([*bench, *args], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines[0].startswith("td3, float32, eager, 1 thread(s): 2 chunks of 2 updates")
    assert "this checkout: median" in lines[1] and "HEAD: median" in lines[2]
    assert float(lines[3].split(":")[1].split()[0]) > 0
    refused = subprocess.run(
        [*bench[:-1], "no-such-revision"], capture_output=True, text=True, timeout=60
    )
    assert refused.returncode == 2
    assert "git could not export 'no-such-revision'" in refused.stderr


def test_throughput_runs_r_td3_with_another_encoder_width() -> None:
    """``--encoder-hidden``: a contender named ``r-td3:hWIDTH`` trains with that GRU width
    (a short eager run prints its rate); a width that is not a positive number is refused."""
    pytest.importorskip("torch")
    bench = [sys.executable, str(REPO / "bench" / "throughput.py")]
    contender = ["--contender", "r-td3:h16", "--steps", "400"]
    result = subprocess.run([*bench, *contender], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    steps_per_s, steps_per_cpu_s, encoder_ms = map(float, result.stdout.split()[-3:])
    assert steps_per_s > 0 and steps_per_cpu_s > 0 and encoder_ms > 0
    observation_dim = get_robot("pendulum").observation_dim
    assert f"feature width {observation_dim + 16}" in result.stdout  # observation + GRU output
    for bad in ("0", "64,wide"):
        refused = subprocess.run(
            [*bench, "--encoder-hidden", bad], capture_output=True, text=True, timeout=120
        )
        assert refused.returncode == 2
        assert f"--encoder-hidden takes positive widths such as 128,64, not '{bad}'" in (
            refused.stderr
        )


def test_update_timings_time_every_update_of_every_variant_in_turns() -> None:
    """Each variant gets all its updates timed (none left out by the turns of ``chunk``)."""
    pytest.importorskip("torch")
    sys.path.insert(0, str(REPO / "bench"))
    try:
        import throughput
    finally:
        sys.path.remove(str(REPO / "bench"))
    variants = {
        "td3": throughput.UpdateVariant("td3"),
        "r-td3 h16": throughput.UpdateVariant("r-td3", encoder_hidden=16),
    }
    times = throughput.update_timings(variants, updates=30, threads=1, chunk=7)
    assert set(times) == set(variants)
    for taken in times.values():
        assert taken.shape == (30,)
        assert (taken > 0).all()  # NaN where an update was never timed


def test_learning_trains_a_row_per_gru_width(tmp_path: Path) -> None:
    """``bench/learning.py --encoder-hidden``: one row (and run) per width for R- algorithms,
    one for the others; each run's config holds its width."""
    pytest.importorskip("torch")
    command = [sys.executable, str(REPO / "bench" / "learning.py"), "--algos", "td3", "r-td3"]
    command += ["--encoder-hidden", "16", "8", "--seeds", "0", "--steps", "400"]
    command += ["--warmup-steps", "300", "--eval-interval", "400", "--eval-episodes", "1"]
    summaries = tmp_path / "summaries"
    result = subprocess.run(
        [*command, "--out", str(tmp_path), "--summaries", str(summaries), "--", "--gamma", "0.98"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    rows = [line.split("|")[0].strip() for line in result.stdout.splitlines() if "|" in line]
    assert rows[1:] == ["td3", "r-td3 h16", "r-td3 h8"]  # after the header
    names = sorted(path.name for path in summaries.iterdir())
    assert names == ["r-td3-h16-seed0.json", "r-td3-h8-seed0.json", "td3-seed0.json"]
    record = json.loads((summaries / "r-td3-h8-seed0.json").read_text())
    assert record["trainer_options"] == ["--gamma", "0.98"] and record["steps"] == 400
    assert [row[0] for row in record["evaluations"]] == [400]
    assert record["final"] == record["best"] == record["evaluations"][0][1]
    for width in (16, 8):
        config = json.loads(
            (tmp_path / f"pendulum-r-td3-h{width}-seed0" / "config.json").read_text()
        )
        assert config["encoder_hidden"] == width
    refused = subprocess.run(
        [*command[:2], "--encoder-hidden", "0"], capture_output=True, text=True, timeout=120
    )
    assert refused.returncode == 2
    assert "--encoder-hidden widths must be at least 1" in refused.stderr
