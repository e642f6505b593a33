"""CPU-aware defaults: bfloat16 only where the CPU multiplies it natively."""

from __future__ import annotations

import dataclasses
import warnings

import pytest

from robotkit.train import config as config_module
from robotkit.train.config import TrainConfig
from robotkit.train.cpu import CpuInfo, native_bfloat16, parse_cpuinfo

AMD_EPYC = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC
flags\t\t: fpu sse sse2 avx avx2 fma bmi2
"""
XEON_AMX = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C
flags\t\t: fpu avx2 avx512f avx512_bf16 amx_bf16 amx_tile
"""


def test_flags_decide_native_bfloat16() -> None:
    assert not native_bfloat16({"avx2", "avx512f"})
    assert native_bfloat16({"avx512_bf16"}) and native_bfloat16({"amx_bf16"})
    amd, xeon = parse_cpuinfo(AMD_EPYC), parse_cpuinfo(XEON_AMX)
    assert amd.model == "AMD EPYC" and not amd.native_bfloat16
    assert xeon.native_bfloat16 and "amx_bf16" in xeon.summary()
    assert "bfloat16 emulated" in amd.summary()


@pytest.mark.parametrize(
    ("cpuinfo", "algo", "expected"),
    [
        (AMD_EPYC, "td3", "float32"),
        (XEON_AMX, "td3", "bfloat16"),
        (XEON_AMX, "r-td3", "bfloat16"),
        (XEON_AMX, "sac", "float32"),  # bfloat16 is the TD3 family's only
    ],
)
def test_auto_resolves_from_the_cpu(
    monkeypatch: pytest.MonkeyPatch, cpuinfo: str, algo: str, expected: str
) -> None:
    monkeypatch.setattr(config_module, "cpu_info", lambda: parse_cpuinfo(cpuinfo))
    resolved = TrainConfig(algo=algo).resolved()
    assert resolved.matmul_precision == expected
    assert resolved.resolved().matmul_precision == expected  # a resolved config stays put


def test_explicit_bfloat16_on_an_emulating_cpu_warns(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(config_module, "cpu_info", lambda: parse_cpuinfo(AMD_EPYC))
    with pytest.warns(RuntimeWarning, match="without native bfloat16 .*AMD EPYC"):
        resolved = TrainConfig(algo="td3", matmul_precision="bfloat16").resolved()
    assert resolved.matmul_precision == "bfloat16"  # asked for, so kept
    monkeypatch.setattr(config_module, "cpu_info", lambda: CpuInfo("x", frozenset({"amx_bf16"})))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        TrainConfig(algo="td3", matmul_precision="bfloat16").resolved()


@pytest.mark.parametrize(
    ("cpuinfo", "compiler", "algo", "expected"),
    [
        (XEON_AMX, True, "r-td3", True),  # bfloat16 natively and a compiler: compile
        (XEON_AMX, False, "r-td3", False),  # no compiler: eager, not an error
        (AMD_EPYC, True, "td3", None),  # float32, 175k updates: a probe at start decides
        (AMD_EPYC, False, "td3", False),  # no compiler: nothing to probe
        (XEON_AMX, True, "sac", False),  # the TD3 family's update only
    ],
)
def test_compile_auto_follows_the_precision_and_the_compiler(
    monkeypatch: pytest.MonkeyPatch, cpuinfo: str, compiler: bool, algo: str, expected: bool
) -> None:
    monkeypatch.setattr(config_module, "cpu_info", lambda: parse_cpuinfo(cpuinfo))
    monkeypatch.setattr(config_module, "compiler_available", lambda: compiler)
    assert TrainConfig(algo=algo).resolved().compile_update is expected
    assert TrainConfig(algo=algo, compile_update=False).resolved().compile_update is False
    stored = TrainConfig(algo=algo).resolved()
    resumed = stored.resumed_with(TrainConfig(algo=algo, steps=300_000))  # --compile not given
    assert resumed.compile_update is expected and resumed.steps == 300_000


@pytest.mark.parametrize(
    ("steps", "warmup_steps", "update_every", "expected"),
    [
        (200_000, 25_000, 1, None),  # 175,001 updates: worth a probe
        (74_998, 25_000, 1, False),  # 49,999 updates (steps 25,000 to 74,998): not paid back
        (74_999, 25_000, 1, None),  # 50,000: the threshold itself
        (200_000, 25_000, 4, False),  # one update every 4 steps: 43,751
    ],
)
def test_compile_auto_probes_only_runs_long_enough_to_pay_back_a_compile(
    monkeypatch: pytest.MonkeyPatch,
    steps: int,
    warmup_steps: int,
    update_every: int,
    expected: bool | None,
) -> None:
    monkeypatch.setattr(config_module, "cpu_info", lambda: parse_cpuinfo(AMD_EPYC))
    monkeypatch.setattr(config_module, "compiler_available", lambda: True)
    config = TrainConfig(
        algo="td3", steps=steps, warmup_steps=warmup_steps, update_every=update_every
    )
    assert config.resolved().compile_update is expected
    assert config_module.PROBE_MIN_UPDATES == 50_000  # the rows above sit on this threshold
    stored = dataclasses.replace(config, steps=10_000).resolved()  # a short run, resumed long
    assert stored.compile_update is False
    assert stored.resumed_with(config).compile_update is expected


def test_this_machine_has_a_compiler_where_ci_installs_one() -> None:
    from robotkit.train.cpu import compiler_available

    assert compiler_available()  # .ci/run installs g++ and python3-dev


def test_a_cxx_that_is_set_is_the_only_compiler_that_counts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Inductor calls ``$CXX`` where it is set: a broken one means no compiler, even with
    g++ on the PATH (auto then trains eagerly instead of failing at the first update)."""
    from robotkit.train.cpu import compiler_available

    monkeypatch.setenv("CXX", "/nonexistent/c++")
    assert not compiler_available()
    monkeypatch.setenv("CXX", "g++")
    assert compiler_available()
