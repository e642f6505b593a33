"""Soak bench (issue #29 part 3): real-time training over a misbehaving MQTT link.

``robotkit train pendulum`` runs in real time (the 60 ms control period) over MQTT against
``robotkit sim-device pendulum`` (real time, streaming every 25 ms), both clients talking
to their own mosquitto through a TCP fault proxy on loopback (``bench/faultproxy.py``; this
kernel has no netem): each chunk held 5 ± 5 ms each way (so an action crosses it twice on
its way to the board, an observation twice on its way back), 1 s stalls of all traffic
every few minutes, dropped connections (an RST; the host's and the board's in turn). The
broker is killed (SIGKILL) and restarted on the same port every 5 minutes, the sim-device
process killed once and started afresh (a board that browns out and reboots). Nothing is
done for the run when a fault happens: it rides through on its own (``--device-patience``).

The trainer runs as ``python bench/soak.py --child DIR train pendulum ...``: robotkit's own
CLI with one probe added, which logs what each control period's ``info`` carries
(``missed_deadline``, ``dropped_frames``, latency) and, at the end, the replay's transition
count. Prints: control periods missed (all, and outside the fault windows), faults ridden
through (``RUN/faults.csv``), steps discarded, transitions lost beyond the interrupted
steps, the trainer's resident memory at start and end, and its evaluations beside an
in-process run of the same steps on the default twin. Writes ``OUT/summary.json``.

Everything runs on 127.0.0.1; everything started is stopped by its PID.

    python bench/soak.py --minutes 5 --out /work/runs/soak5
    python bench/soak.py --minutes 30 --out /work/runs/soak30 --json bench/soak-results/soak30.json

Targets (issue #29): every fault ridden through with no user action; no transition lost
beyond the interrupted steps; memory growth under 50 MB; under 1 % of the control periods
missed outside the fault windows.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from robotkit.devices.local_broker import LocalBroker, free_port
from robotkit.realtime import drop_to_ordinary, raise_to_realtime

ROBOT_ID = "pendulum-01"
PERIOD_S = 0.06
EPISODE_STEPS = 500
EPISODE_S = EPISODE_STEPS * PERIOD_S + 2.1
"""An episode in real time: 500 periods and the 2 s servo stop of its START_EPISODE."""
MIN_SPACING_S = 30.0
"""Two injected faults are at least this far apart."""
WINDOW_AFTER_S = 5.0
"""A fault window ends this long after the first answered step once the fault is over."""
RSS_EVERY_S = 5.0
STEP_COLUMNS = ("t", "phase", "ok", "latency_ms", "period_ms", "missed", "dropped", "ep_steps")


# -- the trainer's side (python bench/soak.py --child DIR train ...) -----------------------------
def child(probe_dir: Path, argv: list[str]) -> None:
    """robotkit's CLI with a probe: each RemoteDevice.step's timing, the replay's count."""
    import robotkit.cli.train as cli_train
    from robotkit.cli import main
    from robotkit.devices import DeviceTimeout
    from robotkit.devices.remote import RemoteDevice
    from robotkit.train.callbacks import Callback
    from robotkit.train.link import DeviceLink
    from robotkit.train.loop import Trainer

    probe_dir.mkdir(parents=True, exist_ok=True)
    log = (probe_dir / "steps.csv").open("w", newline="", buffering=1 << 16)
    rows = csv.writer(log)
    rows.writerow(STEP_COLUMNS)
    phase = ["train"]
    written = [0]

    def flush() -> None:
        log.flush()

    original_step = RemoteDevice.step

    def step(self: RemoteDevice, action: Any) -> Any:
        try:
            reading = original_step(self, action)
        except DeviceTimeout:
            rows.writerow([f"{time.time():.3f}", phase[0], 0, "", "", "", "", self.steps])
            flush()
            raise
        timing = reading.timing
        rows.writerow(
            [
                f"{time.time():.3f}",
                phase[0],
                1,
                f"{timing['latency_ms']:.2f}",
                f"{timing['period_ms']:.2f}",
                int(timing["missed_deadline"]),
                int(timing["dropped_frames"]),
                self.steps,
            ]
        )
        written[0] += 1
        if written[0] % 200 == 0:
            flush()
        return reading

    RemoteDevice.step = step  # type: ignore[method-assign]

    original_evaluate = Trainer._evaluate

    def evaluate(self: Trainer, env: Any, time_s: float) -> None:
        phase[0] = "eval"
        try:
            original_evaluate(self, env, time_s)
        finally:
            phase[0] = "train"

    Trainer._evaluate = evaluate  # type: ignore[method-assign]

    rides = (probe_dir / "rides.csv").open("w", newline="", buffering=1)
    rides.write("start,end,step,phase,outcome\n")
    original_ride = DeviceLink.ride_through

    def ride_through(self: DeviceLink, fault: Any, step: int, run_time_s: float) -> Any:
        start, outcome = time.time(), "gave up"
        try:
            answer = original_ride(self, fault, step, run_time_s)
            outcome = "resumed"
            return answer
        finally:
            rides.write(f"{start:.3f},{time.time():.3f},{step},{phase[0]},{outcome}\n")

    DeviceLink.ride_through = ride_through  # type: ignore[method-assign]

    class Probe(Callback):
        def write(self, trainer: Trainer, final: bool) -> None:
            link = getattr(trainer, "link", None)
            state = {
                "pid": os.getpid(),
                "start_wall": self.start_wall,
                "wall": time.time(),
                "step": trainer.step,
                "episodes": trainer.episode,
                "replay_transitions": trainer.replay.transitions,
                "replay_sampleable": len(trainer.replay) if final else None,
                "faults": getattr(link, "faults", None),
                "downtime_s": getattr(link, "downtime_s", None),
                "final": final,
            }
            path = probe_dir / "probe.json"
            temporary = path.with_suffix(".tmp")
            temporary.write_text(json.dumps(state))
            temporary.replace(path)

        def on_start(self, trainer: Trainer) -> None:
            self.start_wall = time.time()
            self.write(trainer, False)

        def on_step(self, trainer: Trainer) -> bool | None:
            if trainer.step % 100 == 0:
                self.write(trainer, False)
            return None

        def on_end(self, trainer: Trainer, result: Any) -> None:
            flush()
            self.write(trainer, True)

    probe = Probe()
    original_callbacks = cli_train._session_callbacks

    def callbacks(*args: Any, **kwargs: Any) -> list[Any]:
        return [*original_callbacks(*args, **kwargs), probe]

    cli_train._session_callbacks = callbacks  # type: ignore[assignment]
    try:
        main(argv, prog_name="robotkit")
    finally:
        flush()
        log.close()


# -- processes, stopped by PID ------------------------------------------------------------------
def stop(
    process: subprocess.Popen[bytes] | None, number: int = signal.SIGTERM, wait_s: float = 10.0
) -> None:
    """Signal ``process`` by its PID; SIGKILL if it has not gone within ``wait_s``."""
    if process is None or process.poll() is not None:
        return
    os.kill(process.pid, number)
    try:
        process.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MB (psutil if installed, else /proc/PID/status)."""
    try:
        import psutil  # type: ignore[import-untyped]

        return float(psutil.Process(pid).memory_info().rss) / 1e6
    except ImportError:
        pass
    except Exception:
        return None
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024 / 1e6
    except OSError:
        return None
    return None


# -- the plan --------------------------------------------------------------------------------
def plan(minutes: float, steps: int | None) -> dict[str, int]:
    """Steps, warm-up and evaluations that fill ``minutes`` of real time: each episode (and
    each evaluation episode, on the same device) takes about 32 s."""
    short = minutes < 15
    evaluations, episodes = (2, 1) if short else (6, 2)
    overhead_s = 20 + 5 * len(schedule(minutes * 60, 0))
    budget_s = minutes * 60 - overhead_s - evaluations * episodes * EPISODE_S
    if steps is None:
        steps = max(1000, int(budget_s / (EPISODE_S / EPISODE_STEPS)))
    # on a robot an evaluation waits for the episode's end, and one due at the last step is
    # never run: one more episode after the last evaluation's step
    interval = max(100, (steps - EPISODE_STEPS) // evaluations // 100 * 100)
    steps = interval * evaluations + EPISODE_STEPS
    return {
        "steps": steps,
        "warmup_steps": max(100, steps // 10 // 100 * 100),
        "eval_interval": interval,
        "eval_episodes": episodes,
    }


def schedule(duration_s: float, seed: int) -> list[dict[str, Any]]:
    """The faults, in seconds from the first control period: a broker restart every 5
    minutes from 2.5 min, one board reboot at 40 % of the run, 1 s stalls about every 4
    minutes and a dropped connection about every 5 (host and board in turn), never two
    within 30 s of each other, none in the last 30 s."""
    events: list[dict[str, Any]] = []
    t = 150.0
    while t < duration_s - MIN_SPACING_S and len(events) < 100:
        events.append({"at": t, "kind": "broker restart", "down_s": 2.0})
        t += 300.0
    events.append({"at": 0.4 * duration_s, "kind": "board reboot", "down_s": 3.0})
    rng = random.Random(seed)
    stalls = max(1, round(duration_s / 240))
    drops = max(2, round(duration_s / 300))
    wanted = [({"kind": "stall", "down_s": 1.0}, (i + 0.5) / stalls) for i in range(stalls)]
    wanted += [
        ({"kind": f"drop {'host' if i % 2 == 0 else 'device'}", "down_s": 0.0}, (i + 1) / drops)
        for i in range(drops)
    ]
    span = duration_s - MIN_SPACING_S - 40.0
    for event, where in wanted:  # spread out: each near its share of the run, then nudged
        for tries in range(1000):
            wobble = rng.uniform(-0.5, 0.5) * span / max(stalls, drops) * (1 + tries / 100)
            at = min(max(40.0 + where * span + wobble, 40.0), duration_s - MIN_SPACING_S)
            if all(abs(at - other["at"]) >= MIN_SPACING_S for other in events):
                events.append({**event, "at": round(at, 1)})
                break
    return sorted(events, key=lambda event: event["at"])


# -- the run ---------------------------------------------------------------------------------
def sim_device(url: str, log: Path, priority: int) -> subprocess.Popen[bytes]:
    command = [shutil.which("robotkit") or "robotkit", "sim-device", "pendulum", "--mqtt", url]
    return subprocess.Popen(
        [*command, "--priority", str(priority)],
        stdin=subprocess.DEVNULL,
        stdout=log.open("ab"),
        stderr=subprocess.STDOUT,
    )


def wait_for(condition: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.1)


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())  # type: ignore[no-any-return]
    except (OSError, ValueError):
        return None


def train_arguments(
    settings: dict[str, int], run_dir: Path, device: str | None, priority: int = 0
) -> list[str]:
    arguments = [
        "train", "pendulum",
        "--steps", str(settings["steps"]),
        "--warmup-steps", str(settings["warmup_steps"]),
        "--eval-interval", str(settings["eval_interval"]),
        "--eval-episodes", str(settings["eval_episodes"]),
        "--seed", "0",
        "--run-dir", str(run_dir),
    ]  # fmt: skip
    if device is not None:
        arguments += ["--device", device]
    if priority:
        arguments += ["--control-priority", str(priority)]
    return arguments


def twin_run(settings: dict[str, int], run_dir: Path, nice: bool) -> subprocess.Popen[bytes]:
    command = [shutil.which("robotkit") or "robotkit", *train_arguments(settings, run_dir, None)]
    if nice:
        command = ["nice", "-n", "19", *command]
    return subprocess.Popen(
        [*command, "--quiet"],
        stdin=subprocess.DEVNULL,
        stdout=(run_dir.parent / "twin.log").open("ab"),
        stderr=subprocess.STDOUT,
        preexec_fn=drop_to_ordinary,  # the bench may run real-time: this run is ordinary work
    )


def soak(args: argparse.Namespace) -> dict[str, Any]:
    out: Path = args.out
    if (out / "run").exists():
        raise SystemExit(f"{out / 'run'} exists: give a fresh --out")
    out.mkdir(parents=True, exist_ok=True)
    duration_s = args.minutes * 60
    settings = plan(args.minutes, args.steps)
    events = [] if args.no_faults else schedule(duration_s, args.seed)
    broker_port, proxy_port = free_port(), free_port()
    url = f"mqtt://127.0.0.1:{proxy_port}/{ROBOT_ID}"
    # the trainer asks the board (CONFIGURE, again after every reconnect) to stream this often
    trainer_url = url if args.stream_ms is None else f"{url}?stream_period={args.stream_ms / 1e3:g}"
    (out / "plan.json").write_text(json.dumps({"settings": settings, "events": events}, indent=1))
    print(f"soak: {args.minutes:g} min, {settings}, {len(events)} faults planned", flush=True)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from faultproxy import FaultProxy

    if args.priority:  # the broker and the proxy's threads inherit it: the link's own parts
        raise_to_realtime(args.priority)

    broker = LocalBroker.on_loopback(out / "broker", broker_port)
    proxy = FaultProxy(
        proxy_port, broker_port, args.delay_ms / 1e3, args.jitter_ms / 1e3, args.seed
    )
    devices: list[subprocess.Popen[bytes]] = []
    trainer: subprocess.Popen[bytes] | None = None
    twin: subprocess.Popen[bytes] | None = None
    done: list[dict[str, Any]] = []
    rss: list[tuple[float, int, float]] = []
    probe_dir = out / "probe"
    started_wall = time.time()
    load_start = os.getloadavg()
    try:
        broker.start()
        proxy.start()
        devices.append(sim_device(url, out / "device-1.log", args.priority))
        wait_for(lambda: "serving" in (out / "device-1.log").read_text(), 60, "the sim-device")
        trainer = subprocess.Popen(
            [sys.executable, __file__, "--child", str(probe_dir),
             *train_arguments(settings, out / "run", trainer_url, args.priority)],
            stdin=subprocess.DEVNULL,
            stdout=(out / "train.log").open("ab"),
            stderr=subprocess.STDOUT,
        )  # fmt: skip
        if args.twin == "during":
            twin = twin_run(settings, out / "twin", nice=True)
        wait_for(
            lambda: (
                trainer.poll() is not None
                or (read_json(probe_dir / "probe.json") or {}).get("step", 0) > 0
            ),
            300,
            "the trainer's first steps",
        )
        t0 = time.monotonic()
        hard_stop = t0 + duration_s * 1.3 + 180
        pending = list(events)
        last_rss = 0.0
        interrupted = False
        while trainer.poll() is None:
            now = time.monotonic()
            if now - last_rss >= RSS_EVERY_S:
                value = rss_mb(trainer.pid)
                state = read_json(probe_dir / "probe.json") or {}
                if value is not None:
                    rss.append((time.time(), int(state.get("step", 0)), value))
                last_rss = now
            if now > hard_stop and not interrupted:
                print("soak: past the time cap, stopping the trainer (SIGINT)", flush=True)
                os.kill(trainer.pid, signal.SIGINT)
                interrupted = True
                hard_stop = now + 120
            elif now > hard_stop:
                stop(trainer, signal.SIGKILL)
                break
            if pending and now - t0 >= pending[0]["at"]:
                event = pending.pop(0)
                done.append(inject(event, broker, proxy, devices, url, out, args.priority))
                print(
                    f"soak: t={now - t0:6.1f} s {event['kind']}: {done[-1]['detail']}", flush=True
                )
            time.sleep(0.2)
        trainer_rc = trainer.wait(timeout=60)
        end_wall = time.time()
        skipped = [event["kind"] for event in pending]
    finally:
        if trainer is not None:
            stop(trainer, signal.SIGINT, wait_s=60)
        for device in devices:
            stop(device)
        broker.kill()
        proxy.close()
    if twin is None and args.twin != "none":
        twin = twin_run(settings, out / "twin", nice=False)
    if twin is not None:
        try:
            twin.wait(timeout=args.twin_timeout_s)
        except subprocess.TimeoutExpired:
            print("soak: the twin run is past its time cap: stopped", flush=True)
            stop(twin, signal.SIGINT, wait_s=60)
    return analyse(
        out, settings, events, done, skipped, rss, trainer_rc, proxy, broker,
        started_wall, end_wall, load_start, args,
    )  # fmt: skip


def inject(
    event: dict[str, Any],
    broker: LocalBroker,
    proxy: Any,
    devices: list[subprocess.Popen[bytes]],
    url: str,
    out: Path,
    priority: int,
) -> dict[str, Any]:
    """Do ``event`` (blocking for its down time); when it began and ended, wall clock."""
    start = time.time()
    kind = event["kind"]
    if kind == "broker restart":
        broker.kill()
        time.sleep(event["down_s"])
        broker.start()
        detail = f"SIGKILL, {event['down_s']:g} s down, started again on port {broker.port}"
    elif kind == "board reboot":
        stop(devices[-1], signal.SIGKILL)
        time.sleep(event["down_s"])
        devices.append(sim_device(url, out / f"device-{len(devices) + 1}.log", priority))
        detail = f"sim-device SIGKILL, a new one {event['down_s']:g} s later"
    elif kind == "stall":
        proxy.stall(event["down_s"])
        time.sleep(event["down_s"])
        detail = f"all traffic held {event['down_s']:g} s"
    else:
        label = kind.split()[1]
        count = proxy.drop(label)
        detail = f"{count} {label} connection(s) reset (open: {proxy.labels()})"
    return {**event, "start": start, "end": time.time(), "detail": detail}


# -- the figures -----------------------------------------------------------------------------
def read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(q / 100 * len(ordered)) - 1)]


def evaluations(run_dir: Path) -> list[tuple[int, float, float]]:
    return [
        (int(row["steps"]), float(row["eval_mean"]), float(row["eval_std"]))
        for row in read_csv(run_dir / "metrics.csv")
        if row.get("eval_mean")
    ]


def analyse(
    out: Path,
    settings: dict[str, int],
    events: list[dict[str, Any]],
    done: list[dict[str, Any]],
    skipped: list[str],
    rss: list[tuple[float, int, float]],
    trainer_rc: int | None,
    proxy: Any,
    broker: LocalBroker,
    started_wall: float,
    end_wall: float,
    load_start: tuple[float, float, float],
    args: argparse.Namespace,
) -> dict[str, Any]:
    steps = read_csv(out / "probe" / "steps.csv")
    probe = read_json(out / "probe" / "probe.json") or {}
    faults = read_csv(out / "run" / "faults.csv")
    rides = read_csv(out / "probe" / "rides.csv")  # the same faults, on the wall clock
    answered = [row for row in steps if row["ok"] == "1"]
    times = [float(row["t"]) for row in answered]

    def first_answer_after(t: float) -> float:
        for value in times:  # in time order
            if value > t:
                return value
        return t

    # fault windows: each injected fault from its start until 5 s after the first answered
    # control period once it is over; each faults.csv row likewise (a fault not injected)
    windows: list[tuple[float, float]] = []
    for event in done:
        windows.append((event["start"] - 0.5, first_answer_after(event["end"]) + WINDOW_AFTER_S))
    timeout_s = 0.5 + 5 * PERIOD_S  # RemoteDevice's default: silence before a fault
    for ride in rides:
        at, back = float(ride["start"]), float(ride["end"])
        windows.append((at - timeout_s - 1.0, first_answer_after(back) + WINDOW_AFTER_S))

    def in_window(t: float) -> bool:
        return any(low <= t <= high for low, high in windows)

    outside = [row for row in answered if not in_window(float(row["t"]))]
    missed_all = sum(int(row["missed"]) for row in answered)
    missed_outside = sum(int(row["missed"]) for row in outside)
    latencies = [float(row["latency_ms"]) for row in outside]
    cut = [row for row in steps if row["ok"] == "0"]
    train_cut = [row for row in cut if row["phase"] == "train"]
    train_answered = sum(1 for row in answered if row["phase"] == "train")
    interrupted_steps = sum(int(row["ep_steps"] or 0) for row in train_cut)

    # which injected fault caused which faults.csv rows
    caused = []
    for event in done:
        rows = [
            ride
            for ride in rides
            if event["start"] - 1.0 <= float(ride["start"]) <= event["end"] + 20.0
        ]
        caused.append(
            {
                "kind": event["kind"],
                "at_s": event["at"],
                "faults": len(rows),
                "outcomes": sorted({row["outcome"] for row in rows}),
                "phases": [row["phase"] for row in rows],
                "downtime_s": [round(float(r["end"]) - float(r["start"]), 2) for r in rows],
                "detail": event["detail"],
            }
        )
    resumed = sum(1 for row in faults if row["outcome"] == "resumed")
    gave_up = sum(1 for row in faults if row["outcome"] != "resumed")

    rss_start = next((value for _, step, value in rss if step >= 1), None)
    learning = settings["warmup_steps"] + 200
    rss_learning = next((value for _, step, value in rss if step >= learning), None)
    rss_end = rss[-1][2] if rss else None
    final_step = int(probe.get("step", 0))
    transitions = probe.get("replay_transitions")
    replay_row_bytes = (128 + 6) * 4 + 4 + 4 + 4 + 1  # features, action, reward, flag, valid
    twin_curve = evaluations(out / "twin")
    soak_curve = evaluations(out / "run")
    summary: dict[str, Any] = {
        "command": " ".join(["python", "bench/soak.py", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(started_wall)),
        "cpu": cpu_model(),
        "load_average_start": [round(x, 2) for x in load_start],
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "wall_minutes": round((end_wall - started_wall) / 60, 2),
        "settings": settings,
        "link": f"proxy {args.delay_ms:g} ± {args.jitter_ms:g} ms each way per crossing, "
        f"the board streaming every {args.stream_ms or 25:g} ms",
        "trainer_exit_code": trainer_rc,
        "steps_done": final_step,
        "steps_planned": settings["steps"],
        "episodes": probe.get("episodes"),
        "faults_injected": len(done),
        "faults_skipped": skipped,
        "faults_rows": len(faults),
        "faults_not_injected": len(rides) - sum(event["faults"] for event in caused),
        "faults_resumed": resumed,
        "faults_gave_up": gave_up,
        "downtime_s": round(sum(float(row["downtime_s"]) for row in faults), 2),
        "by_fault": caused,
        "control_periods": len(answered),
        "missed_periods": missed_all,
        "control_periods_outside_windows": len(outside),
        "missed_periods_outside_windows": missed_outside,
        "missed_outside_pct": round(100 * missed_outside / max(len(outside), 1), 3),
        "fault_window_s": round(sum(high - low for low, high in windows), 1),
        "latency_ms_outside_p50_p99_max": [
            percentile(latencies, 50),
            percentile(latencies, 99),
            max(latencies, default=None),
        ],
        "dropped_frames": sum(int(row["dropped"]) for row in answered),
        "steps_discarded": len(cut),
        "steps_discarded_train": len(train_cut),
        "steps_discarded_eval": len(cut) - len(train_cut),
        "interrupted_episode_steps_kept": interrupted_steps,
        "answered_train_steps": train_answered,
        "replay_transitions": transitions,
        "replay_sampleable": probe.get("replay_sampleable"),
        "transitions_lost": None if transitions is None else train_answered - int(transitions),
        "rss_mb_start": rss_start,
        "rss_mb_learning_start": rss_learning,
        "rss_mb_end": rss_end,
        "rss_growth_mb": None if rss_start is None or rss_end is None else rss_end - rss_start,
        "replay_rows_mb": round(final_step * replay_row_bytes / 1e6, 1),
        "rss_samples": len(rss),
        "broker_starts": broker.starts,
        "proxy": vars(proxy.stats),
        "evaluations_soak": soak_curve,
        "evaluations_twin": twin_curve,
    }
    summary["targets"] = {
        "every fault ridden through, no user action": trainer_rc == 0
        and gave_up == 0
        and final_step == settings["steps"],
        "0 transitions lost beyond the interrupted steps": summary["transitions_lost"] == 0
        and transitions == final_step,
        "memory growth under 50 MB": summary["rss_growth_mb"] is not None
        and summary["rss_growth_mb"] < 50,
        "under 1% of periods missed outside fault windows": summary["missed_outside_pct"] < 1.0,
    }
    return summary


def cpu_model() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def report(summary: dict[str, Any]) -> str:
    s = summary
    lines = [
        f"soak: {s['command']}",
        f"  {s['date']}, {s['cpu']}, load {s['load_average_start']} -> {s['load_average_end']}, "
        f"{s['wall_minutes']} min wall",
        f"  link: {s['link']}; {s['faults_injected']} faults injected "
        f"({', '.join(sorted({e['kind'] for e in s['by_fault']}))}); "
        f"skipped: {s['faults_skipped'] or 'none'}",
        f"  trainer exit {s['trainer_exit_code']}, {s['steps_done']:,} / "
        f"{s['steps_planned']:,} steps, {s['episodes']} episodes",
        f"  faults ridden through: {s['faults_resumed']} resumed, {s['faults_gave_up']} gave up "
        f"(faults.csv rows {s['faults_rows']}), {s['downtime_s']} s waiting",
    ]
    for event in s["by_fault"]:
        lines.append(
            f"    t={event['at_s']:7.1f} s {event['kind']:15s} -> {event['faults']} fault(s) "
            f"{'/'.join(event['outcomes']) or '-'} in {'/'.join(event['phases']) or '-'}, "
            f"down {event['downtime_s']} s"
        )
    lines.append(f"    faults not injected by the bench: {s['faults_not_injected']}")
    p50, p99, worst = s["latency_ms_outside_p50_p99_max"]
    lines += [
        f"  control periods missed: {s['missed_periods']} of {s['control_periods']:,} in all; "
        f"{s['missed_periods_outside_windows']} of {s['control_periods_outside_windows']:,} "
        f"outside the fault windows ({s['missed_outside_pct']} %; windows {s['fault_window_s']} s)",
        f"  action -> acknowledging observation outside the windows: p50 {fmt(p50)} ms, "
        f"p99 {fmt(p99)} ms, max {fmt(worst)} ms; dropped frames {s['dropped_frames']}",
        f"  steps discarded (action sent, no answer): {s['steps_discarded']} "
        f"({s['steps_discarded_train']} training, {s['steps_discarded_eval']} evaluation); "
        f"steps of interrupted episodes kept: {s['interrupted_episode_steps_kept']}",
        f"  transitions: {s['answered_train_steps']:,} answered training steps, replay holds "
        f"{s['replay_transitions']} ({s['replay_sampleable']} sampleable): "
        f"lost {s['transitions_lost']}",
        f"  trainer RSS: {fmt(s['rss_mb_start'])} MB at start, "
        f"{fmt(s['rss_mb_learning_start'])} MB once learning, {fmt(s['rss_mb_end'])} MB at end: "
        f"growth {fmt(s['rss_growth_mb'])} MB "
        f"(replay rows written: {s['replay_rows_mb']} MB)",
        "  evaluations (step: soak over MQTT | in-process twin):",
    ]
    twin = {step: (mean, std) for step, mean, std in s["evaluations_twin"]}
    soak_steps = [step for step, _, _ in s["evaluations_soak"]]
    for step, mean, std in s["evaluations_soak"]:
        near = min(twin, key=lambda t: abs(t - step)) if twin else None
        other = (
            f"{twin[near][0]:8.1f} ± {twin[near][1]:6.1f} (step {near})"
            if near is not None
            else "-"
        )
        lines.append(f"    {step:6d}: {mean:8.1f} ± {std:6.1f} | {other}")
    for step, (mean, std) in twin.items():
        if not soak_steps:
            lines.append(f"    {step:6d}: - | {mean:8.1f} ± {std:6.1f}")
    lines.append(
        "  targets: "
        + "; ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in s["targets"].items())
    )
    return "\n".join(lines)


def fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        child(Path(sys.argv[2]), sys.argv[3:])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--out", type=Path, required=True, help="a fresh folder for the run")
    parser.add_argument("--steps", type=int, default=None, help="[what fills --minutes]")
    parser.add_argument("--delay-ms", type=float, default=5.0)
    parser.add_argument("--jitter-ms", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=0, help="the fault schedule and the jitter")
    parser.add_argument(
        "--stream-ms",
        type=float,
        default=None,
        help="ask the board to stream this often (the trainer's URL stream_period) "
        "[the board's own: 25 ms]",
    )
    parser.add_argument(
        "--twin",
        choices=("after", "during", "none"),
        default="after",
        help="the in-process twin run of the same steps: after the soak, or beside it (nice 19)",
    )
    parser.add_argument(
        "--no-faults",
        action="store_true",
        help="the same link and plan without a fault: the baseline a soak's curve is held to",
    )
    parser.add_argument(
        "--priority",
        type=int,
        default=0,
        help="run the link's parts (broker, proxy, the board's serving loop) and the trainer's "
        "control loop under SCHED_RR at this priority (train --control-priority); the "
        "learner and the in-process twin run stay ordinary [0: all ordinary]",
    )
    parser.add_argument("--twin-timeout-s", type=float, default=1800.0)
    parser.add_argument("--json", type=Path, default=None, help="also write the summary here")
    args = parser.parse_args()
    # a SIGTERM (or a SIGINT to a background job, which Python then ignores) still stops what
    # the bench started: SystemExit runs the cleanup in soak()'s finally
    signal.signal(signal.SIGTERM, lambda number, frame: sys.exit(128 + number))
    summary = soak(args)
    text = report(summary)
    print(text, flush=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (args.out / "report.txt").write_text(text + "\n")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
