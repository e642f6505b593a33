"""Transport bench: action → acknowledging observation round trip, and the control rate held.

Starts its own mosquitto (loopback, free port, TCP_NODELAY) unless --broker is given, and
serves the pendulum twin with ``robotkit sim-device`` in a separate process (so server and
host do not share a GIL). Prints:

1. round trip p50/p99 from sending an action to receiving the observation that acknowledges
   it, lockstep twin, over MQTT (QoS 0) and over a pty; and PING round trips (QoS 1
   command, QoS 1 event) to show TCP_NODELAY at work;
2. real-time mode: for a ladder of control rates, missed deadlines over --seconds each; the
   highest rate held with no missed deadline (and with at most 0.1 %), beside what a bare
   sleep-then-spin loop misses on the same machine;
3. with --train-steps: R-TD3 trained over MQTT in real time, without and with gradient
   updates, and the action intervals the device saw.

Reference (issue #5, this machine class): paho + mosquitto on loopback QoS 0 about 0.35 ms
p50, 1 ms p99; QoS 1 about 88 ms without TCP_NODELAY, under 1 ms with it.
Targets: lockstep MQTT round trip p99 ≤ 2 ms; 50 Hz held for 60 s with ≤ 0.1 % missed.

    python bench/transport.py                 # short: 5 s per rate
    python bench/transport.py --seconds 60    # the issue's 60 s per rate
    python bench/transport.py --train-steps 600   # do gradient updates stretch the period?
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from robotkit.devices import make_device
from robotkit.devices.local_broker import LocalBroker
from robotkit.devices.remote import RemoteDevice
from robotkit.robots.pendulum import PENDULUM


@contextlib.contextmanager
def mosquitto() -> Iterator[str]:
    """A broker of the bench's own on a free loopback port (TCP_NODELAY), by PID."""
    with (
        tempfile.TemporaryDirectory() as directory,
        LocalBroker.on_loopback(Path(directory)) as broker,
    ):
        yield f"mqtt://127.0.0.1:{broker.port}"


@contextlib.contextmanager
def sim_device(*args: str, log: Path | None = None) -> Iterator[subprocess.Popen[str]]:
    """``robotkit sim-device pendulum ARGS`` in a subprocess; its stderr goes to ``log``."""
    with contextlib.ExitStack() as stack:
        err = stack.enter_context(log.open("w")) if log else subprocess.DEVNULL
        process = subprocess.Popen(
            [sys.executable, "-m", "robotkit", "sim-device", "pendulum", *args],
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        )
        try:
            yield process
        finally:
            if process.poll() is None:
                os.kill(process.pid, signal.SIGTERM)
            try:
                process.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                print(f"  (sim-device {process.pid} ignored SIGTERM for 10 s: killed)")
                os.kill(process.pid, signal.SIGKILL)
                process.communicate()


def connect(url: str) -> RemoteDevice:
    for _ in range(100):
        try:
            device = make_device(PENDULUM, url)
            assert isinstance(device, RemoteDevice)
            return device
        except Exception:  # the server is still starting
            time.sleep(0.2)
    raise RuntimeError(f"no device at {url}")


def percentiles(values: list[float]) -> str:
    p50, p99 = np.percentile(values, [50, 99])
    return f"p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  max {max(values):6.2f} ms  (n={len(values)})"


def round_trips(device: RemoteDevice, steps: int) -> list[float]:
    device.reset(seed=0)
    latencies = []
    action = np.zeros(1, np.float32)
    for step in range(steps):
        if step and step % PENDULUM.max_episode_steps == 0:
            device.reset()
        latencies.append(device.step(action).timing["latency_ms"])
    return latencies[20:]  # warm-up


def pings(device: RemoteDevice, count: int) -> list[float]:
    return [device.ping() * 1e3 for _ in range(count)]


def pacing_alone(rate: float, seconds: float) -> tuple[int, int]:
    """Missed slots of a bare sleep-then-spin loop at ``rate``: what the machine allows
    before any transport is involved (on a loaded machine this is the real limit)."""
    from robotkit.devices.remote import sleep_until

    period, steps = 1.0 / rate, int(seconds * rate)
    slack = max(0.001, 0.05 * period)
    slot, missed = time.perf_counter() + period, 0
    for _ in range(steps):
        if time.perf_counter() > slot + slack:
            missed += 1
            slot = time.perf_counter()
        else:
            sleep_until(slot)
        slot += period
    return missed, steps


def rate_ladder(base: str, rates: list[float], seconds: float, stream_ms: float) -> None:
    best_clean, best_tolerant = None, None
    for rate in rates:
        period = 1.0 / rate
        query = f"?period={period}&timeout=1&stream_period={stream_ms / 1e3}&servo_stop_ms=0"
        device = connect(base + query)
        try:
            steps = int(seconds * rate)
            device.reset(seed=0)
            latencies, periods = [], []
            for _ in range(steps):
                timing = device.step(np.zeros(1, np.float32)).timing
                latencies.append(timing["latency_ms"])
                if timing["period_ms"]:
                    periods.append(timing["period_ms"])
            missed = device.missed_deadlines
            dropped = device.dropped_frames
        finally:
            device.close()
        share = missed / steps
        jitter = np.percentile(np.abs(np.array(periods) - period * 1e3), 99)
        print(
            f"  {rate:6.1f} Hz  {steps:6d} steps  missed {missed:4d} ({share:.3%})  dropped "
            f"{dropped:3d}  ack latency p50 {np.median(latencies):.2f} ms p99 "
            f"{np.percentile(latencies, 99):.2f} ms  period error p99 {jitter:.3f} ms"
        )
        alone, alone_steps = pacing_alone(rate, min(seconds, 5.0))
        print(f"            pacing alone, no transport: missed {alone}/{alone_steps}")
        if missed == 0:
            best_clean = rate
        if share <= 0.001:
            best_tolerant = rate
    print(
        f"  highest rate with no missed deadline: {best_clean} Hz; with ≤0.1 %: {best_tolerant} Hz"
    )


def training_intervals(url: str, steps: int, extra: list[str]) -> None:
    """Train R-TD3 against the real-time served twin at the robot's control period, once
    with no gradient update (warm-up covers every step) and once with one per step, and
    print the action intervals the device saw: do updates stretch the control period?"""
    for label, warmup in (("no updates", steps), ("an update per step", min(100, steps // 2))):
        with tempfile.TemporaryDirectory() as run_dir:
            log = Path(run_dir) / "sim-device.log"
            with sim_device("--mqtt", url, "--stream-period", "0.005", log=log):
                command = [sys.executable, "-m", "robotkit", "train", "pendulum"]
                command += ["--algo", "r-td3", "--device", url, "--steps", str(steps)]
                command += ["--warmup-steps", str(warmup), "--eval-interval", str(10 * steps)]
                command += ["--run-dir", f"{run_dir}/run", "--quiet", *extra]
                time.sleep(1.0)  # the server connects
                started = time.perf_counter()
                subprocess.run(command, check=True, capture_output=True)
                wall = time.perf_counter() - started
            err = log.read_text()
        summary = [line for line in err.splitlines() if line.startswith("stopped:")]
        intervals = summary[0].split("; action intervals ")[-1] if summary else "(no summary)"
        print(f"  {label:20s} {steps} steps in {wall:5.1f} s; action intervals {intervals}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--broker", help="mqtt://host:port of a broker (default: start one)")
    parser.add_argument("--steps", type=int, default=2000, help="lockstep round trips")
    parser.add_argument("--seconds", type=float, default=5.0, help="per rate, real-time mode")
    parser.add_argument("--rates", default="16.67,50,100,200", help="control rates in Hz")
    parser.add_argument("--stream-ms", type=float, default=2.0, help="real-time stream period")
    parser.add_argument(
        "--train-steps",
        type=int,
        default=0,
        help="also train R-TD3 over MQTT for this many steps, with and without updates",
    )
    parser.add_argument(
        "--train-args", default="", help="extra 'robotkit train' options, e.g. '--batch-size 64'"
    )
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    with contextlib.ExitStack() as stack:
        broker = args.broker or stack.enter_context(mosquitto())
        url = f"{broker}/bench-pendulum"
        print("lockstep round trip, action -> acknowledging observation (includes one twin step)")
        with sim_device("--mqtt", url, "--lockstep"):
            device = connect(url + "?period=0&timeout=2")
            try:
                print(f"  MQTT QoS 0     {percentiles(round_trips(device, args.steps))}")
                print(f"  MQTT PING QoS1 {percentiles(pings(device, 300))}")
            finally:
                device.close()
        with sim_device("--serial", "--lockstep") as process:
            assert process.stdout is not None
            path = process.stdout.readline().split(": ", 1)[1].strip()
            device = connect(f"serial://{path}?period=0&timeout=2")
            try:
                print(f"  pty            {percentiles(round_trips(device, args.steps))}")
                print(f"  pty PING       {percentiles(pings(device, 300))}")
            finally:
                device.close()
        print(
            f"real time over MQTT ({args.seconds:g} s per rate, stream every {args.stream_ms} ms)"
        )
        with sim_device("--mqtt", url, "--stream-period", str(args.stream_ms / 1e3)):
            rate_ladder(url, rates, args.seconds, args.stream_ms)
        if args.train_steps:
            print("training over MQTT, real time, the pendulum's 60 ms period")
            training_intervals(url, args.train_steps, args.train_args.split())


if __name__ == "__main__":
    main()
