"""A board (or a served twin) over MQTT or serial, behind the Device interface.

:class:`RemoteDevice` keeps a fixed control period: each action goes out on its slot (sleep,
then busy-wait the last millisecond), and :meth:`RemoteDevice.step` returns the first
observation that acknowledges it (``ack_seq`` ≥ the action's ``seq``), so the agent computes
in what is left of the period. ``Reading.timing`` (and so the env's ``info``) carries
``latency_ms``, ``missed_deadline``, ``dropped_frames`` and their running totals.
A silent device or a lost link: a best-effort ``SAFE_STOP``, then :class:`DeviceTimeout`.

:meth:`RemoteDevice.upload_policy` sends a board policy blob (``policy.rkp``) and
:meth:`RemoteDevice.set_mode` hands the servos to it: the board then steps the policy in its
own control tick. ``step`` still works in on-board mode: the action it sends is not applied,
only acknowledged, so the env's loop, its rewards and its pacing stay as they are.
"""

from __future__ import annotations

import time
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn
from urllib.parse import parse_qs, urlparse

import numpy as np

from robotkit.devices.base import Action, DeviceError, DeviceTimeout, Reading
from robotkit.devices.transports import Transport
from robotkit.mcu.core import SafetyFlag
from robotkit.protocol import (
    NO_ACK,
    ROBOT_KIND_OF,
    Ack,
    AckStatus,
    ActionDiscrete,
    ActionTable,
    Body,
    CalibrationData,
    Codec,
    Configure,
    ControlMode,
    Empty,
    Error,
    ErrorCode,
    MessageId,
    Mode,
    Observation,
    Packet,
    PolicyBegin,
    PolicyChunk,
    RobotKind,
    StartEpisode,
    Stream,
)
from robotkit.protocol import Action as ActionBody
from robotkit.protocol.messages import POLICY_CHUNK_MAX
from robotkit.robots.base import RobotSpec

POLICY_ERRORS = frozenset(
    {
        ErrorCode.POLICY_TOO_LARGE,
        ErrorCode.POLICY_SEQUENCE,
        ErrorCode.POLICY_TRUNCATED,
        ErrorCode.POLICY_BAD_CRC,
        ErrorCode.POLICY_WRONG_ROBOT,
        ErrorCode.POLICY_WRONG_SHAPE,
        ErrorCode.POLICY_BAD_FORMAT,
        ErrorCode.NO_POLICY,
    }
)


class PolicyRefusedError(DeviceError):
    """The device refused a policy upload or MODE onboard; ``code`` says why. It stays under
    host control, with no policy (a refused upload) or the one it had (a refused MODE)."""

    def __init__(self, message: str, code: ErrorCode) -> None:
        super().__init__(message)
        self.code = code


_HALF = 1 << 31
_SPIN_S = 0.001
"""The last stretch before an action's slot is busy-waited (sleep overshoots by ~0.1 ms+)."""


def seq_reached(ack: int, seq: int) -> bool:
    """``ack`` is at or past ``seq`` in u32 sequence arithmetic (``NO_ACK`` never is)."""
    return ack != NO_ACK and ((ack - seq) & 0xFFFF_FFFF) < _HALF


def sleep_until(deadline: float) -> None:
    """Sleep, then busy-wait, until ``time.perf_counter()`` reaches ``deadline``."""
    remaining = deadline - time.perf_counter()
    if remaining > _SPIN_S:
        time.sleep(remaining - _SPIN_S)
    while time.perf_counter() < deadline:
        time.sleep(0)  # spin without holding the GIL: paho's thread must not wait for it


@dataclass(frozen=True)
class RemoteOptions:
    """How the host drives a remote device (URL query parameters or keyword options)."""

    control_period_s: float | None = None
    """Fixed time between two actions; None: the robot spec's period; 0: no pacing
    (lockstep tests, as fast as the device answers)."""
    timeout_s: float | None = None
    """Longest wait for an acknowledging observation; None: 0.5 s + 5 control periods."""
    command_timeout_s: float = 2.0
    """Longest wait for a command's ACK (the servo stop of START_EPISODE comes on top)."""
    servo_stop_ms: int = 2000
    """Servo stop before each episode (the 2 s pause)."""
    stream_period_s: float | None = None
    """Ask the device to stream this often (CONFIGURE); None: leave the device's setting."""
    filter_alpha: float | None = None
    """Ask the device for this action filter coefficient; None: leave it."""
    deadline_slack_s: float | None = None
    """An action that leaves later than its slot by more than this is a missed deadline;
    None: 1 ms or 5 % of the period, whichever is more."""

    _QUERY = {  # noqa: RUF012 - URL parameter -> field
        "period": "control_period_s",
        "timeout": "timeout_s",
        "command_timeout": "command_timeout_s",
        "servo_stop_ms": "servo_stop_ms",
        "stream_period": "stream_period_s",
        "alpha": "filter_alpha",
        "slack": "deadline_slack_s",
    }

    @classmethod
    def build(cls, query: dict[str, str], options: dict[str, Any]) -> RemoteOptions:
        values: dict[str, Any] = {}
        for key, text in query.items():
            if key not in cls._QUERY:
                raise ValueError(f"unknown device URL parameter {key!r}: use {sorted(cls._QUERY)}")
            try:
                values[cls._QUERY[key]] = float(text)
            except ValueError:
                raise ValueError(f"device URL parameter {key}={text!r} is not a number") from None
        values.update(options)
        if "servo_stop_ms" in values:
            values["servo_stop_ms"] = int(values["servo_stop_ms"])
        try:
            return cls(**values)
        except TypeError as error:
            raise ValueError(f"unknown device option: {error}") from None


class RemoteDevice:
    """The Device protocol over a transport to a board that speaks ``robotkit.protocol``."""

    def __init__(
        self,
        spec: RobotSpec,
        transport: Transport,
        discrete: bool = False,
        options: RemoteOptions | None = None,
    ) -> None:
        self.spec = spec
        self.discrete = discrete
        self.transport = transport
        self.options = options or RemoteOptions()
        self.codec = Codec(ROBOT_KIND_OF[spec.name])
        period = self.options.control_period_s
        self.control_period_s = spec.control_period_s if period is None else float(period)
        self.timeout_s = self.options.timeout_s or 0.5 + 5 * self.control_period_s
        slack = self.options.deadline_slack_s
        self.deadline_slack_s = max(0.001, 0.05 * self.control_period_s) if slack is None else slack
        self._action_seq = 0
        self._command_seq = 0
        self._last_obs_seq: int | None = None
        self._slot: float | None = None
        self._last_send: float | None = None
        self._streaming = False
        self._closed = False
        self.mode = ControlMode.HOST
        """Who drives the servos (:meth:`set_mode`)."""
        self.missed_deadlines = 0
        self.dropped_frames = 0
        self.steps = 0
        self.observed: list[Reading] | None = None
        """When a list, every observation received is appended to it, also those a step
        passes over (a real-time board streams faster than the host steps) or a command
        waits past: a safety bit raised for one tick (SPIN) shows there."""
        try:
            self.ping()
            if self.options.stream_period_s is not None or self.options.filter_alpha is not None:
                self.configure(self.options.filter_alpha, self.options.stream_period_s)
            if discrete:
                self.send_action_table()
        except BaseException:
            self.transport.close()
            raise

    # -- commands --------------------------------------------------------------------------
    def _next_command_seq(self) -> int:
        self._command_seq = (self._command_seq + 1) & 0xFFFF_FFFF or 1
        return self._command_seq

    def _receive(self, deadline: float, waiting_for: str) -> Packet | None:
        """The next decodable packet before ``deadline``; raises when the link is lost."""
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                return None
            data = self.transport.receive(remaining)
            if data is None:
                error = self.transport.link_error()
                if error is not None:
                    self._fail(f"{error} (while waiting for {waiting_for})")
                continue
            wrong_robot = self.codec.rejected["wrong_robot"]
            packet = self.codec.decode(data)
            if packet is None:
                if self.codec.rejected["wrong_robot"] > wrong_robot:
                    kind = RobotKind._value2member_map_.get(data[1], data[1])
                    name = kind.name.lower() if isinstance(kind, RobotKind) else f"kind {kind}"
                    raise DeviceError(
                        f"{self.transport.description} is a {name}, not a {self.spec.name}: "
                        "check the robot id in the device URL"
                    )
                continue
            if isinstance(packet.body, Error):
                body = packet.body
                message = (
                    f"{self.transport.description} reported {body.code.name} for "
                    f"message 0x{body.offending_message_id:02X} seq {body.offending_seq}: "
                    f"{body.text}"
                )
                if body.code in POLICY_ERRORS:
                    raise PolicyRefusedError(message, body.code)
                raise DeviceError(message)
            if self.observed is not None and isinstance(packet.body, Observation):
                self.observed.append(self._reading(packet, {}))
            return packet

    def command(self, body: Body, extra_timeout_s: float = 0.0) -> tuple[Ack, list[Packet]]:
        """Send a command; return its ACK and the events that came before it."""
        seq = self._next_command_seq()
        self.transport.send(self.codec.encode(body, seq=seq, device_time_us=_now_us()))
        deadline = time.perf_counter() + self.options.command_timeout_s + extra_timeout_s
        events: list[Packet] = []
        name = body.message_id.name
        while True:
            packet = self._receive(deadline, f"the ACK of {name}")
            if packet is None:
                status = getattr(self.transport, "device_status", None)
                hint = f" (its status topic says {status!r})" if status else ""
                self._fail(
                    f"{self.transport.description}: no answer to {name} within "
                    f"{self.options.command_timeout_s + extra_timeout_s:g} s{hint}; is the device "
                    "powered and connected, and are the robot id and robot right?"
                )
            body_in = packet.body
            if isinstance(body_in, Ack) and body_in.acked_seq == seq:
                return body_in, events
            if packet.header.message_id is not MessageId.OBSERVATION:
                events.append(packet)

    def ping(self) -> float:
        """Round trip of a PING in seconds."""
        start = time.perf_counter()
        self.command(Empty(MessageId.PING))
        return time.perf_counter() - start

    def configure(self, filter_alpha: float | None, stream_period_s: float | None) -> None:
        body = Configure(filter_alpha or 0.0, round((stream_period_s or 0.0) * 1e6))
        ack, _ = self.command(body)
        if ack.status is not AckStatus.OK:
            raise DeviceError(
                f"device refused filter alpha {filter_alpha} / stream period {stream_period_s} s "
                f"({ack.status.name})"
            )

    def send_action_table(self) -> None:
        """Send the spec's discrete action table (ACTION_TABLE), so the board executes the
        command steps the policy was trained with. A board older than protocol version 3
        does not answer (it drops the packet), and would execute its own steps."""
        deltas = self.spec.discrete_steps
        try:
            ack, _ = self.command(ActionTable(deltas))
        except DeviceTimeout as timeout:
            if self.transport.link_error() is not None:
                raise  # the link went, not the table
            raise DeviceError(
                f"{self.transport.description}: no answer to ACTION_TABLE, though the device "
                "answered PING: it most likely predates protocol version 3 and would move the "
                f"servo by its own steps, not {list(deltas)}. Flash this kit's firmware "
                "(robotkit flash), or serve the twin with this robotkit's sim-device."
            ) from timeout
        if ack.status is not AckStatus.OK:
            raise DeviceError(
                f"device refused the discrete action table {list(deltas)} ({ack.status.name})"
            )

    def set_streaming(self, enabled: bool) -> None:
        self.command(Stream(enabled))
        self._streaming = enabled

    def read_calibration(self) -> bytes:
        _, events = self.command(Empty(MessageId.READ_CALIBRATION))
        for packet in events:
            if isinstance(packet.body, CalibrationData):
                return packet.body.record
        raise DeviceError("device acknowledged READ_CALIBRATION without sending the record")

    def write_calibration(self, record: bytes) -> None:
        ack, _ = self.command(CalibrationData(MessageId.WRITE_CALIBRATION, record))
        if ack.status is not AckStatus.OK:
            raise DeviceError(f"device refused the calibration record ({ack.status.name})")

    def upload_policy(
        self,
        blob: bytes,
        progress: Callable[[int, int], None] | None = None,
        window: int | None = None,
    ) -> None:
        """Send a board policy blob (POLICY_BEGIN, POLICY_CHUNKs, POLICY_COMMIT);
        :class:`PolicyRefusedError` if the device refuses it (it then holds no policy and
        stays in host mode). ``progress(acknowledged, total)`` is called as chunks are
        acknowledged.

        Up to ``window`` chunks travel before their ACKs come back (the device takes them in
        order and answers each in order); the transport's ``send_window`` by default (MQTT:
        :data:`~robotkit.devices.transports.mqtt.SEND_WINDOW`; serial: 1, each chunk
        acknowledged before the next). One round trip per chunk was what made an upload
        over MQTT crawl: about 3 ms a chunk on loopback, 46 ms through a broker without
        TCP_NODELAY, and a blob is thousands of chunks."""
        blob = bytes(blob)
        if window is None:
            window = int(getattr(self.transport, "send_window", 1))
        window = max(1, window)
        self._policy_command(PolicyBegin(len(blob), zlib.crc32(blob)))
        in_flight: deque[tuple[int, int]] = deque()  # (command seq, blob bytes up to its end)
        refused: PolicyRefusedError | None = None
        for offset in range(0, len(blob), POLICY_CHUNK_MAX):
            while len(in_flight) >= window and refused is None:
                refused = self._policy_ack(in_flight, len(blob), progress)
            if refused is not None:
                break  # send no more: the device refuses all that follows a refusal
            body = PolicyChunk(offset, blob[offset : offset + POLICY_CHUNK_MAX])
            seq = self._next_command_seq()
            self.transport.send(self.codec.encode(body, seq=seq, device_time_us=_now_us()))
            in_flight.append((seq, offset + len(body.data)))
        while in_flight:  # the rest, a refusal's too, so none is left for a later command
            refusal = self._policy_ack(in_flight, len(blob), progress)
            refused = refused or refusal
        if refused is not None:
            raise refused
        self._policy_command(Empty(MessageId.POLICY_COMMIT))

    def _policy_ack(
        self,
        in_flight: deque[tuple[int, int]],
        total: int,
        progress: Callable[[int, int], None] | None,
    ) -> PolicyRefusedError | None:
        """Wait for the ACK of the oldest chunk in flight (and take any later ones' that
        came with it); the refusal the device sent, if it sent one."""
        deadline = time.perf_counter() + self.options.command_timeout_s
        oldest = in_flight[0][0]
        refused: PolicyRefusedError | None = None
        while True:
            try:
                packet = self._receive(deadline, "the ACK of POLICY_CHUNK")
            except PolicyRefusedError as error:  # its ACK follows
                refused = refused or error
                continue
            if packet is None:
                self._fail(
                    f"{self.transport.description}: no answer to POLICY_CHUNK within "
                    f"{self.options.command_timeout_s:g} s ({len(in_flight)} chunks "
                    "unacknowledged); is the device powered and connected?"
                )
            body = packet.body
            if not (isinstance(body, Ack) and body.acked_message_id == MessageId.POLICY_CHUNK):
                continue
            if not any(seq == body.acked_seq for seq, _ in in_flight):
                continue  # a stale ACK
            while in_flight and seq_reached(body.acked_seq, in_flight[0][0]):
                _, acknowledged = in_flight.popleft()
            if progress is not None and refused is None and body.status is AckStatus.OK:
                progress(acknowledged, total)
            if body.status is not AckStatus.OK and refused is None:
                refused = PolicyRefusedError(
                    f"device refused POLICY_CHUNK ({body.status.name})", ErrorCode.POLICY_SEQUENCE
                )
            if seq_reached(body.acked_seq, oldest):
                return refused

    def set_mode(self, mode: ControlMode) -> None:
        """Host control, or the loaded on-board policy (refused without one). SAFE_STOP, and
        so :meth:`close`, returns the device to host control."""
        self._policy_command(Mode(ControlMode(mode)))
        self.mode = ControlMode(mode)

    def _policy_command(self, body: Body) -> None:
        ack, _ = self.command(body)  # a refusal's ERROR comes before its ACK, and raises
        if ack.status is not AckStatus.OK:
            raise DeviceError(f"device refused {body.message_id.name} ({ack.status.name})")

    def safe_stop(self) -> None:
        """Best effort: the device may be gone, so nothing waits for an answer."""
        try:
            seq = self._next_command_seq()
            self.transport.send(
                self.codec.encode(Empty(MessageId.SAFE_STOP), seq=seq, device_time_us=_now_us())
            )
        except Exception:
            pass
        self._streaming = False
        self.mode = ControlMode.HOST

    def _fail(self, message: str) -> NoReturn:
        self.safe_stop()
        raise DeviceTimeout(message)

    # -- device interface ------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Reading:
        if not self._streaming:
            self.set_streaming(True)
        extra = self.options.servo_stop_ms / 1000.0
        ack, _ = self.command(StartEpisode(self.options.servo_stop_ms, seed), extra)
        if ack.status is not AckStatus.OK:
            raise DeviceError(f"device refused START_EPISODE ({ack.status.name})")
        deadline = time.perf_counter() + self.timeout_s
        while True:
            packet = self._receive(deadline, "the episode's first observation")
            if packet is None:
                self._fail(
                    f"{self.transport.description}: no observation within {self.timeout_s:.2f} s "
                    "of the episode's start"
                )
            if isinstance(packet.body, Observation) and seq_reached(
                packet.header.seq, ack.next_obs_seq
            ):
                break
        self._last_obs_seq = packet.header.seq
        self._slot = None
        self._last_send = None
        self.missed_deadlines = 0
        self.dropped_frames = 0
        self.steps = 0
        return self._reading(packet, {})

    def step(self, action: Action) -> Reading:
        if self._last_obs_seq is None:
            raise DeviceError("call reset() before step()")
        period = self.control_period_s
        missed = False
        if period > 0 and self._slot is not None:
            if time.perf_counter() > self._slot + self.deadline_slack_s:
                missed = True
            else:
                sleep_until(self._slot)
        body: Body
        if self.discrete:
            body = ActionDiscrete(int(action))  # type: ignore[arg-type]
        else:
            body = ActionBody(np.asarray(action, dtype=np.float32).reshape(self.spec.action_dim))
        self._action_seq = (self._action_seq + 1) & 0xFFFF_FFFF or 1
        seq = self._action_seq
        sent = time.perf_counter()
        self.transport.send(self.codec.encode(body, seq=seq, device_time_us=_now_us()))
        # Missed slots are not made up: the next slot is one period after this action.
        self._slot = (sent if missed or self._slot is None else self._slot) + period
        interval = sent - self._last_send if self._last_send is not None else 0.0
        self._last_send = sent
        deadline = sent + self.timeout_s
        dropped = 0
        while True:
            packet = self._receive(deadline, f"the observation acknowledging action {seq}")
            if packet is None:
                self._fail(
                    f"{self.transport.description}: no observation acknowledged action {seq} "
                    f"within {self.timeout_s:.2f} s; the device went silent (safe stop sent)"
                )
            if not isinstance(packet.body, Observation):
                continue
            previous = self._last_obs_seq
            if previous is not None and seq_reached(packet.header.seq, previous + 1):
                dropped += (packet.header.seq - previous - 1) & 0xFFFF_FFFF
            self._last_obs_seq = packet.header.seq
            if seq_reached(packet.header.ack_seq, seq):
                break
        latency = time.perf_counter() - sent
        self.steps += 1
        self.missed_deadlines += missed
        self.dropped_frames += dropped
        timing = {
            "latency_ms": latency * 1e3,
            "period_ms": interval * 1e3,
            "missed_deadline": float(missed),
            "dropped_frames": float(dropped),
            "missed_deadlines_total": float(self.missed_deadlines),
            "dropped_frames_total": float(self.dropped_frames),
        }
        return self._reading(packet, timing)

    def _reading(self, packet: Packet, timing: dict[str, float]) -> Reading:
        header = packet.header
        assert isinstance(packet.body, Observation)
        return Reading(
            observation=packet.body.values,
            device_time_us=header.device_time_us,
            seq=header.seq,
            ack_seq=-1 if header.ack_seq == NO_ACK else header.ack_seq,
            safety=SafetyFlag(header.safety & 0x7F),
            timing=timing,
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.transport.link_error() is None:
            self.safe_stop()
        self.transport.close()

    def __enter__(self) -> RemoteDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _now_us() -> int:
    return time.monotonic_ns() // 1000


# -- factories (robotkit.devices.make_device dispatches here) --------------------------------
def make_mqtt_device(spec: RobotSpec, url: str, discrete: bool, **options: Any) -> RemoteDevice:
    """``mqtt[s]://[user:password@]host[:port]/robot-id[?period=0.06&timeout=1]``."""
    from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport

    address = MqttAddress.parse(url)
    settings = RemoteOptions.build(dict(address.query), options)
    transport = MqttTransport(address, role="host")
    return RemoteDevice(spec, transport, discrete, settings)


def make_serial_device(spec: RobotSpec, url: str, discrete: bool, **options: Any) -> RemoteDevice:
    """``serial:///dev/ttyACM0[?baud=921600&period=0.06]``."""
    from robotkit.devices.transports.serial import BAUD_RATE, SerialTransport

    parts = urlparse(url)
    path = parts.netloc + parts.path  # serial:///dev/ttyACM0, or serial://COM3 on Windows
    if not path:
        raise ValueError(f"bad serial device URL {url!r}: use serial:///dev/ttyACM0")
    query = {key: values[-1] for key, values in parse_qs(parts.query).items()}
    baud = int(query.pop("baud", BAUD_RATE))
    settings = RemoteOptions.build(query, options)
    try:
        transport = SerialTransport.open(path, baud)
    except OSError as error:
        raise DeviceError(str(error)) from None
    return RemoteDevice(spec, transport, discrete, settings)
