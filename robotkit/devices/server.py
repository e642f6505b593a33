"""The twin served as a device: it answers the wire protocol as a board's firmware does.

``robotkit sim-device`` runs a :class:`DeviceServer` on an MQTT or serial transport, so the
whole hardware path (codec, broker or line, timeouts, the host's fixed control period)
runs with no hardware. Two modes:

- **real time** (a board's behaviour): physics is paced to wall time, an action is applied
  the moment it arrives, and an observation is published every stream period on the
  device's own clock;
- **lockstep** (fast tests): each action advances the twin one control period and produces
  exactly one observation; nothing streams on its own.

The twin's reset simulates START_EPISODE's 2 s servo stop at once; in real time the server
then waits it out in wall time before it answers, as a board does.

A host may upload a policy blob (POLICY_BEGIN, POLICY_CHUNK, POLICY_COMMIT) and switch to it
(MODE onboard), as on a board (``robotkit.mcu.policy``): then each tick the blob steps on the
tick's observation with the numpy mirror of the board's runner, and its action goes to the
twin's MCU as a host action would (filter, safety loop). Host actions are then acknowledged,
not applied: in real time they only pace the host; in lockstep each is the clock of one
tick, as in host mode.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from robotkit.calibration import CalibrationError, CalibrationRecord
from robotkit.devices.base import Device, Reading
from robotkit.devices.transports import Transport
from robotkit.mcu.core import SafetyFlag
from robotkit.mcu.policy import PolicyRefused, PolicySlot
from robotkit.protocol import (
    NO_ACK,
    ROBOT_KIND_OF,
    Ack,
    AckStatus,
    Action,
    ActionDiscrete,
    ActionTable,
    Body,
    CalibrationData,
    Codec,
    Configure,
    Empty,
    Error,
    ErrorCode,
    MessageId,
    Mode,
    Observation,
    Packet,
    PolicyBegin,
    PolicyChunk,
    SafetyTrip,
    StartEpisode,
    Stream,
)

TRIP_BITS = int(SafetyFlag(0x7F) & ~SafetyFlag.SERVO_STOP)
DEFAULT_STREAM_PERIOD_S = 0.025
"""The authors' board streams every 25 ms."""
MAX_SERVO_STOP_MS = 60_000
"""A longer servo stop is refused (BAD_VALUE): no host can park a board for days."""
MIN_STREAM_PERIOD_US = 2000
MAX_STREAM_PERIOD_US = 1_000_000


class RealtimeTwin(Protocol):
    """What real-time serving needs from a twin: apply on arrival, advance, sample."""

    def reset(self, seed: int | None) -> Reading: ...

    def apply(self, action: np.ndarray | int) -> None: ...

    def advance(self, seconds: float) -> None: ...

    def sample(self) -> Reading: ...


class _StepwiseRealtime:
    """Any twin in real time: one lockstep ``step`` per control period with the latest
    action (its stream period is the control period)."""

    def __init__(self, twin: Device) -> None:
        self.twin = twin
        self.period = twin.spec.control_period_s
        self._owed = 0.0
        self._action: np.ndarray | int = (
            2 if twin.discrete else np.zeros(twin.spec.action_dim, np.float32)
        )
        self._reading: Reading | None = None

    def reset(self, seed: int | None) -> Reading:
        self._owed = 0.0
        self._reading = self.twin.reset(seed=seed)
        return self._reading

    def apply(self, action: np.ndarray | int) -> None:
        self._action = action

    def advance(self, seconds: float) -> None:
        self._owed += seconds
        while self._owed >= self.period:
            self._owed -= self.period
            self._reading = self.twin.step(self._action)

    def sample(self) -> Reading:
        assert self._reading is not None
        return self._reading


def realtime_driver(twin: Device) -> RealtimeTwin:
    """The twin itself where it offers ``apply``/``advance``/``sample`` (both robotkit
    twins do), else one lockstep step per control period."""
    if all(callable(getattr(twin, name, None)) for name in ("apply", "advance", "sample")):
        return twin  # type: ignore[return-value]
    return _StepwiseRealtime(twin)


@dataclass
class ServerStats:
    """What a server did (printed by ``sim-device`` on exit; read by tests)."""

    actions: int = 0
    observations: int = 0
    episodes: int = 0
    commands: int = 0
    errors_sent: int = 0
    overruns: int = 0
    """Stream ticks the server was too late for (real time)."""
    policy_steps: int = 0
    """Ticks the on-board policy acted on."""
    rejected: Counter[str] = field(default_factory=Counter)
    action_intervals_ms: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))
    """Wall time between consecutive actions within an episode (the host's control period
    as the device sees it)."""

    def summary(self) -> str:
        rejected = {k: v for k, v in self.rejected.items() if v}
        text = (
            f"{self.episodes} episodes, {self.actions} actions, {self.observations} "
            f"observations, {self.commands} commands, {self.errors_sent} errors sent, "
            f"{self.overruns} stream overruns, rejected {sum(rejected.values())} {rejected}"
        )
        if self.policy_steps:
            text += f", {self.policy_steps} on-board policy steps"
        if len(self.action_intervals_ms) >= 2:
            p50, p99 = np.percentile(self.action_intervals_ms, [50, 99])
            text += (
                f"; action intervals p50 {p50:.2f} ms, p99 {p99:.2f} ms, "
                f"max {max(self.action_intervals_ms):.2f} ms"
            )
        return text


class DeviceServer:
    """Serve ``twin`` on ``transport`` with the firmware's protocol semantics."""

    def __init__(
        self,
        twin: Device,
        transport: Transport,
        lockstep: bool = False,
        stream_period_s: float = DEFAULT_STREAM_PERIOD_S,
        encoder_mount_offset_counts: float = 0.0,
    ) -> None:
        """``encoder_mount_offset_counts`` (pendulum): simulate an encoder mounted that many
        counts off (the twin's raw count reads that much more), which the calibration's
        ``encoder_offset_counts`` corrects.

        The calibration record a host writes reaches the twin (``install_calibration``),
        which applies it where the board's firmware does: the pendulum's encoder offset on
        the raw count before the virtual MCU derives the speed, the arm ADC's conversion,
        the servos' trims and the IMU's level offsets. A twin without
        ``install_calibration`` keeps the record unapplied."""
        self.twin = twin
        self.spec = twin.spec
        self.transport = transport
        self.lockstep = lockstep
        self.codec = Codec(ROBOT_KIND_OF[self.spec.name])
        self.stream_period_s = stream_period_s
        self.encoder_mount_offset_counts = encoder_mount_offset_counts
        if encoder_mount_offset_counts:
            mount = getattr(twin, "mount_encoder_offset", None)
            if mount is None:
                raise ValueError(
                    f"an encoder mount offset needs a pendulum twin, not {type(twin).__name__}"
                )
            mount(encoder_mount_offset_counts)
        self.calibration = CalibrationRecord.default(self.spec.name)
        self.stats = ServerStats(rejected=self.codec.rejected)
        self.policy = PolicySlot(self.codec.kind)
        """The board's policy store, runner and control mode."""
        self._last_observation: np.ndarray | None = None
        self._driver = None if lockstep else realtime_driver(twin)
        self._obs_seq = 0
        self._event_seq = 0
        self._ack_seq = NO_ACK
        self._streaming = False
        self._episode = False
        self._last_safety = 0
        self._last_action_at: float | None = None
        self._starting: tuple[float, Packet, Reading] | None = None
        """Real time: (when, START_EPISODE, first reading) while the servo stop runs."""
        self._stop = threading.Event()
        self._anchor = time.perf_counter()

    # -- output --------------------------------------------------------------------------
    def _send_event(self, body: Body, safety: int = 0) -> None:
        self._event_seq = (self._event_seq + 1) & 0xFFFF_FFFF or 1
        self.transport.send(
            self.codec.encode(body, self._event_seq, self._ack_seq, self._time_us(), safety)
        )

    def _time_us(self) -> int:
        return round((time.perf_counter() - self._anchor) * 1e6)

    def _error(self, code: ErrorCode, packet: Packet | None, text: str) -> None:
        self.stats.errors_sent += 1
        message_id = packet.header.message_id if packet else 0
        seq = packet.header.seq if packet else 0
        self._send_event(Error(code, message_id, seq, text))

    @property
    def calibration(self) -> CalibrationRecord:
        """The record the board keeps; setting it applies it to the twin, as the firmware
        applies a record it accepts."""
        return self._calibration

    @calibration.setter
    def calibration(self, record: CalibrationRecord) -> None:
        self._calibration = record
        install = getattr(self.twin, "install_calibration", None)
        if install is not None:
            install(record)

    def _observed(self, reading: Reading) -> np.ndarray:
        return np.asarray(reading.observation, dtype=np.float32)

    def _publish(self, reading: Reading, observed: np.ndarray | None = None) -> None:
        self._obs_seq = (self._obs_seq + 1) & 0xFFFF_FFFF or 1
        safety = int(reading.safety)
        raised = safety & TRIP_BITS & ~self._last_safety
        self._last_safety = safety
        observed = self._observed(reading) if observed is None else observed
        self._last_observation = observed
        self.transport.send(
            self.codec.encode(
                Observation(observed),
                self._obs_seq,
                self._ack_seq,
                reading.device_time_us,
                safety,
            )
        )
        self.stats.observations += 1
        if raised:
            self._send_event(SafetyTrip(raised), safety)

    # -- input ---------------------------------------------------------------------------
    def handle(self, data: bytes) -> None:
        """Act on one received packet (bad ones are counted by the codec and dropped)."""
        wrong_robot = self.codec.rejected["wrong_robot"]
        packet = self.codec.decode(data)
        if packet is None:
            if self.codec.rejected["wrong_robot"] > wrong_robot:
                self._error(ErrorCode.WRONG_ROBOT, None, f"this device is a {self.spec.name}")
            return
        body = packet.body
        if isinstance(body, Action | ActionDiscrete):
            self._on_action(packet)
        elif packet.header.message_id in (MessageId.OBSERVATION, *_EVENTS):
            self._error(ErrorCode.UNKNOWN_MESSAGE, packet, "devices do not take that message")
        else:
            self.stats.commands += 1
            self._on_command(packet)

    def _policy_action(self, observation: np.ndarray) -> np.ndarray | int:
        """The on-board policy's action for ``observation``, in the form a host sends."""
        self.stats.policy_steps += 1
        action = self.policy.act(observation)
        if hasattr(self.twin, "discrete"):
            self.twin.discrete = isinstance(action, int)
        return action if isinstance(action, int) else np.clip(action, -1.0, 1.0)

    def _on_action(self, packet: Packet) -> None:
        body = packet.body
        if not self._episode:
            self._error(ErrorCode.BAD_ACTION, packet, "no episode: send START_EPISODE first")
            return
        if self.policy.onboard:  # the policy drives: acknowledged (the host's pace), not applied
            self._ack_seq = packet.header.seq
            if self._driver is None:  # lockstep: this packet is the clock of one tick
                assert self._last_observation is not None
                self._publish(self.twin.step(self._policy_action(self._last_observation)))
            return
        action: np.ndarray | int
        if isinstance(body, ActionDiscrete):
            if not 0 <= body.index < len(self.spec.discrete_actions):
                self._error(ErrorCode.BAD_ACTION, packet, f"no discrete action {body.index}")
                return
            action = int(body.index)
        else:
            assert isinstance(body, Action)
            if not np.all(np.isfinite(body.values)):
                self._error(ErrorCode.BAD_ACTION, packet, "non-finite action")
                return
            action = np.clip(body.values, -1.0, 1.0)
        if hasattr(self.twin, "discrete"):
            self.twin.discrete = isinstance(action, int)  # a board takes either form
        self.stats.actions += 1
        self._ack_seq = packet.header.seq
        arrived = time.perf_counter()
        if self._last_action_at is not None:
            self.stats.action_intervals_ms.append((arrived - self._last_action_at) * 1e3)
        self._last_action_at = arrived
        if self._driver is None:
            self._publish(self.twin.step(action))
        else:
            self._catch_up()
            self._driver.apply(action)

    def _ack(self, packet: Packet, status: AckStatus = AckStatus.OK) -> None:
        self._send_event(
            Ack(packet.header.message_id, status, packet.header.seq, (self._obs_seq + 1) or 1)
        )

    def _on_command(self, packet: Packet) -> None:
        body = packet.body
        if isinstance(body, StartEpisode):
            if body.servo_stop_ms > MAX_SERVO_STOP_MS:
                self._ack(packet, AckStatus.BAD_VALUE)
                return
            self._ack_seq = NO_ACK
            self._last_safety = 0
            self._episode = False
            reading = self._driver.reset(body.seed) if self._driver else self.twin.reset(body.seed)
            self.stats.episodes += 1
            if self._driver is None:
                self._begin_episode(packet, reading)
            else:  # a board answers when its servo stop is over: wait it out in wall time
                ready = time.perf_counter() + body.servo_stop_ms / 1000.0
                self._starting = (ready, packet, reading)
        elif isinstance(body, Stream):
            self._streaming = body.enabled
            self._ack(packet)
        elif isinstance(body, Configure):
            self._configure(packet, body)
        elif isinstance(body, ActionTable):
            self._action_table(packet, body)
        elif isinstance(body, CalibrationData):
            try:
                record = CalibrationRecord.from_bytes(body.record, self.spec.name)
            except CalibrationError as error:
                self._ack(packet, AckStatus.BAD_CALIBRATION)
                self._error(ErrorCode.BAD_PACKET, packet, str(error)[:64])
                return
            self.calibration = record
            self._ack(packet)
        elif isinstance(body, Empty) and body.message_id is MessageId.READ_CALIBRATION:
            self._send_event(CalibrationData(MessageId.CALIBRATION, self.calibration.to_bytes()))
            self._ack(packet)
        elif isinstance(body, Empty) and body.message_id is MessageId.SAFE_STOP:
            self._streaming = False
            self._episode = False
            self._starting = None
            self.policy.to_host()
            self._ack(packet)
        elif isinstance(body, PolicyBegin | PolicyChunk | Mode) or (
            isinstance(body, Empty) and body.message_id is MessageId.POLICY_COMMIT
        ):
            self._on_policy(packet)
        else:  # PING
            self._ack(packet)

    def _on_policy(self, packet: Packet) -> None:
        body = packet.body
        try:
            if isinstance(body, PolicyBegin):
                self.policy.begin(body.size, body.crc32)
            elif isinstance(body, PolicyChunk):
                self.policy.chunk(body.offset, body.data)
            elif isinstance(body, Mode):
                self.policy.set_mode(body.mode)
            else:
                self.policy.commit()
        except PolicyRefused as refused:  # the reason first, then the ACK (as the board)
            self._error(refused.code, packet, refused.text[:64])
            self._ack(packet, refused.status)
            return
        self._ack(packet)

    def _begin_episode(self, packet: Packet, reading: Reading) -> None:
        self._starting = None
        self._episode = True
        self._last_action_at = None
        self.policy.reset()
        self._ack(packet)
        observed = self._observed(reading)
        if self._driver is not None and self.policy.onboard:  # the board acts on it at once
            self._driver.apply(self._policy_action(observed))
        self._publish(reading, observed)
        self._restart_clock()

    def _configure(self, packet: Packet, body: Configure) -> None:
        period = body.stream_period_us
        alpha = body.filter_alpha
        if (period and not MIN_STREAM_PERIOD_US <= period <= MAX_STREAM_PERIOD_US) or not (
            0.0 <= alpha <= 1.0
        ):
            self._ack(packet, AckStatus.BAD_VALUE)
            return
        if period:
            self.stream_period_s = period * 1e-6
        set_filter_alpha = getattr(getattr(self.twin, "mcu", None), "set_filter_alpha", None)
        if alpha and set_filter_alpha is not None:
            set_filter_alpha(alpha)
            self._keep_mcu_setting(filter_alpha=alpha)
        self._ack(packet)

    def _action_table(self, packet: Packet, body: ActionTable) -> None:
        """ACTION_TABLE: the twin's MCU executes these command steps from now on."""
        config = getattr(self.twin, "mcu_config", None)
        if not hasattr(config, "command_deltas"):  # a robot without discrete actions
            self._ack(packet, AckStatus.BAD_VALUE)
            return
        try:
            self._keep_mcu_setting(command_deltas=body.command_deltas)
        except ValueError:  # the MCU's configuration checks the steps
            self._ack(packet, AckStatus.BAD_VALUE)
            return
        self._ack(packet)

    def _keep_mcu_setting(self, **changes: Any) -> None:
        """A board keeps CONFIGURE's and ACTION_TABLE's settings until it restarts. The twin
        builds a fresh MCU from ``mcu_config`` at every episode, so they go there, and into
        the MCU of the episode under way."""
        config = replace(self.twin.mcu_config, **changes)  # type: ignore[attr-defined]
        self.twin.mcu_config = config  # type: ignore[attr-defined]
        self.twin.mcu.config = config  # type: ignore[attr-defined]

    # -- loops ---------------------------------------------------------------------------
    def _restart_clock(self) -> None:
        self._wall = time.perf_counter()
        self._next_tick = self._wall + self.stream_period_s

    def _catch_up(self) -> None:
        """Advance physics to wall time (real time)."""
        now = time.perf_counter()
        assert self._driver is not None
        self._driver.advance(now - self._wall)
        self._wall = now

    def stop(self) -> None:
        """Ask :meth:`serve` to return (from another thread or a signal handler)."""
        self._stop.set()

    def serve(self, duration_s: float | None = None) -> ServerStats:
        """Serve until :meth:`stop` (or for ``duration_s``); returns the statistics."""
        end = None if duration_s is None else time.perf_counter() + duration_s
        self._restart_clock()
        while not self._stop.is_set():
            now = time.perf_counter()
            if end is not None and now >= end:
                break
            wait = 0.05
            if self._ticking():
                wait = min(wait, max(0.0, self._next_tick - now))
            if self._starting is not None:
                wait = min(wait, max(0.0, self._starting[0] - now))
            data = self.transport.receive(wait)
            if data is not None:
                self.handle(data)
            if self._starting is not None and time.perf_counter() >= self._starting[0]:
                self._begin_episode(self._starting[1], self._starting[2])
            if self._ticking():
                self._tick()
        return self.stats

    def _ticking(self) -> bool:
        """Real time, in an episode, and streaming or on-board (the policy needs the tick)."""
        return (
            self._driver is not None and self._episode and (self._streaming or self.policy.onboard)
        )

    def _tick(self) -> None:
        now = time.perf_counter()
        if now < self._next_tick:
            return
        assert self._driver is not None
        self._driver.advance(self._next_tick - self._wall)
        self._wall = self._next_tick
        reading = self._driver.sample()
        observed = self._observed(reading)
        if self.policy.onboard:  # as the board: tick, policy, action, then the observation
            self._driver.apply(self._policy_action(observed))
        if self._streaming:
            self._publish(reading, observed)
        self._next_tick += self.stream_period_s
        if now - self._next_tick > self.stream_period_s:  # far behind: skip, do not burst
            self.stats.overruns += 1
            skipped = now - self._next_tick
            self._driver.advance(skipped)
            self._wall += skipped
            self._next_tick = now + self.stream_period_s

    def close(self) -> None:
        self.transport.close()
        self.twin.close()


_EVENTS = (MessageId.ACK, MessageId.SAFETY_TRIP, MessageId.ERROR, MessageId.CALIBRATION)


class ServerThread:
    """A server on a background thread (tests, examples): ``with ServerThread(s): ...``."""

    def __init__(self, server: DeviceServer) -> None:
        self.server = server
        self._thread = threading.Thread(target=server.serve, name="robotkit-sim-device")
        self._thread.daemon = True

    def __enter__(self) -> DeviceServer:
        self._thread.start()
        return self.server

    def __exit__(self, *exc: object) -> None:
        self.server.stop()
        self._thread.join(timeout=5)
        self.server.close()


def open_server(
    robot: str,
    mqtt_url: str | None = None,
    serial_path: str | None = None,
    lockstep: bool = False,
    stream_period_s: float = DEFAULT_STREAM_PERIOD_S,
    twin_url: str = "twin",
    encoder_mount_offset_counts: float = 0.0,
    broker_wait_s: float | None = None,
) -> tuple[DeviceServer, str]:
    """A server for ``robot``'s twin on MQTT or serial, and where it listens.

    ``serial_path`` ``"pty"`` opens a pseudo-terminal (the returned string is its path); any
    other path is opened with pyserial as the device's end of a line. On MQTT it waits for
    the broker as a board does, at most ``broker_wait_s`` seconds (None: until it answers).
    """
    from robotkit.devices.twin import make_twin
    from robotkit.robots import get_robot

    if (mqtt_url is None) == (serial_path is None):
        raise ValueError("serve on exactly one of MQTT or serial")
    spec = get_robot(robot)
    transport: Transport
    if mqtt_url is not None:
        from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport

        address = MqttAddress.parse(mqtt_url)
        transport = MqttTransport(
            address, role="device", wait_for_broker=True, wait_limit_s=broker_wait_s
        )
        where = str(address)
    else:
        from robotkit.devices.transports.serial import PtyEndpoint, SerialTransport

        if serial_path == "pty":
            endpoint = PtyEndpoint()
            transport = endpoint.transport()
            where = endpoint.path
        else:
            assert serial_path is not None
            transport = SerialTransport.open(serial_path)
            where = serial_path
    try:
        twin = make_twin(spec, twin_url, discrete=False)
    except BaseException:
        transport.close()
        raise
    try:
        server = DeviceServer(
            twin,
            transport,
            lockstep=lockstep,
            stream_period_s=stream_period_s,
            encoder_mount_offset_counts=encoder_mount_offset_counts,
        )
    except BaseException:
        transport.close()
        twin.close()
        raise
    return server, where
