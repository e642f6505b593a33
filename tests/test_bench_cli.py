"""``robotkit bench``: lists and runs the benchmarks of a source checkout."""

from __future__ import annotations

from click.testing import CliRunner

from robotkit.cli import main


def test_bench_lists_the_benchmarks() -> None:
    result = CliRunner().invoke(main, ["bench"])
    assert result.exit_code == 0, result.output
    names = result.output.split()
    assert {"env-speed", "throughput", "inference", "transport"} <= set(names)


def test_bench_runs_one_and_passes_its_options() -> None:
    result = CliRunner().invoke(main, ["bench", "env-speed", "--help"])
    assert result.exit_code == 0, result.output


def test_unknown_bench_is_a_one_line_error() -> None:
    result = CliRunner().invoke(main, ["bench", "warp-drive"])
    assert result.exit_code != 0
    assert "unknown benchmark 'warp-drive'" in result.output


def test_a_failing_bench_reports_its_status() -> None:
    result = CliRunner().invoke(main, ["bench", "env-speed", "--no-such-option"])
    assert result.exit_code != 0
    assert "env-speed exited with status 2" in result.output
