"""MQTT link (paho-mqtt 2.x): topics ``robotkit/<robot-id>/{obs,action,cmd,event,status}``.

QoS 0 for observations and actions, QoS 1 for commands and events, a retained ``status``
with the last will ``offline``. TCP_NODELAY is set on the client's socket (and must be on
the broker: mosquitto ``set_tcp_nodelay true``), else a QoS 1 round trip waits about 88 ms
for Nagle's algorithm and the peer's delayed ACK. paho's network thread reconnects with
backoff; received packets wait in a queue for :meth:`MqttTransport.receive`.
"""

from __future__ import annotations

import contextlib
import os
import queue
import socket
import ssl
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Any, Literal
from urllib.parse import parse_qs, unquote, urlparse

from robotkit.devices.base import DeviceError, DeviceUnreachable
from robotkit.protocol.messages import QOS_OF_TOPIC, TOPIC_OF, MessageId

Role = Literal["host", "device"]

PASSWORD_VARIABLE = "ROBOTKIT_MQTT_PASSWORD"
"""Password for a URL that names a user but no password (keeps it out of command lines)."""

SUBSCRIBES = {"host": ("obs", "event", "status"), "device": ("action", "cmd")}
"""The topics each end reads (so the other end publishes them): one source for the
clients and the broker's ACL (``robotkit.devices.broker_config``)."""
_LOST = b""  # queued when the connection drops, to wake a waiting receive()
SEND_WINDOW = 32
"""Policy chunks a host sends before their ACKs come back (``RemoteDevice.upload_policy``).
Each is a QoS 1 ``cmd`` publish, and MQTT delivers one client's QoS 1 messages to a topic in
order, so the device takes them as it would one by one. Past 20 in flight (paho's and
mosquitto's default) paho holds the rest and mosquitto queues them (up to 1000 a client by
default), so none is dropped; a board's TCP window paces the rest. On a loaded two-core host
32 took an upload from about 40 KiB/s (one chunk at a time) to about 80, and through a broker
without TCP_NODELAY (mosquitto's default) from under 3 KiB/s to as much."""


@dataclass(frozen=True)
class MqttAddress:
    """Where a robot is on MQTT: parsed from ``mqtt[s]://[user[:pass]@]host[:port]/robot-id``
    (a user without password takes it from ``$ROBOTKIT_MQTT_PASSWORD``)."""

    host: str
    port: int
    robot_id: str
    username: str | None = None
    password: str | None = None
    tls: bool = False
    ca_file: str | None = None
    """CA bundle for TLS (``?ca=``); the system's when absent."""
    insecure: bool = False
    """TLS without checking the broker's certificate (``?insecure=1``; tests only)."""
    query: tuple[tuple[str, str], ...] = ()
    """Other query parameters (device options such as ``period``), in order."""

    @classmethod
    def parse(cls, url: str) -> MqttAddress:
        parts = urlparse(url)
        if parts.scheme not in ("mqtt", "mqtts"):
            raise ValueError(f"not an MQTT URL: {url!r} (mqtt://host:port/robot-id)")
        robot_id = parts.path.strip("/")
        if not parts.hostname or not robot_id or "/" in robot_id or "+" in robot_id:
            raise ValueError(
                f"bad MQTT device URL {url!r}: use mqtt://[user:password@]host[:port]/robot-id"
            )
        tls = parts.scheme == "mqtts"
        query = {key: values[-1] for key, values in parse_qs(parts.query).items()}
        known = {"ca", "insecure"}
        try:
            port = parts.port or (8883 if tls else 1883)
        except ValueError as error:
            raise ValueError(f"bad port in {url!r}: {error}") from None
        return cls(
            host=parts.hostname,
            port=port,
            robot_id=robot_id,
            username=unquote(parts.username) if parts.username else None,
            password=(
                unquote(parts.password)
                if parts.password
                else os.environ.get(PASSWORD_VARIABLE)
                if parts.username
                else None
            ),
            tls=tls,
            ca_file=query.get("ca"),
            insecure=query.get("insecure", "0") not in ("0", "", "false"),
            query=tuple((k, v) for k, v in query.items() if k not in known),
        )

    def topic(self, name: str) -> str:
        return f"robotkit/{self.robot_id}/{name}"

    def __str__(self) -> str:
        scheme = "mqtts" if self.tls else "mqtt"
        return f"{scheme}://{self.host}:{self.port}/{self.robot_id}"


def _tls_context(address: MqttAddress) -> ssl.SSLContext:
    try:
        context = ssl.create_default_context(cafile=address.ca_file)
    except (OSError, ssl.SSLError) as error:
        raise DeviceError(f"cannot load the CA file {address.ca_file}: {error}") from None
    if address.insecure:
        context.check_hostname = False
        context.verify_mode = ssl.CERT_NONE
    return context


def _probe_tls(address: MqttAddress, context: ssl.SSLContext, timeout_s: float) -> None:
    """Shake hands once before paho does: paho leaks its socket when the handshake fails,
    and this gives the certificate problem in words."""
    try:
        with (
            socket.create_connection((address.host, address.port), timeout=timeout_s) as raw,
            context.wrap_socket(raw, server_hostname=address.host),
        ):
            pass
    except ssl.SSLError as error:
        raise DeviceError(f"cannot reach the MQTT broker at {address}: {error}") from None
    except OSError as error:
        raise DeviceUnreachable(f"cannot reach the MQTT broker at {address}: {error}") from None


class MqttTransport:
    """One MQTT client: the host's end (subscribes obs, event) or a device's (action, cmd)."""

    send_window = SEND_WINDOW
    """Commands a host may have in flight unacknowledged (a policy upload's chunks)."""

    def __init__(
        self,
        address: MqttAddress,
        role: Role = "host",
        connect_timeout_s: float = 5.0,
        keepalive_s: int = 5,
        wait_for_broker: bool = False,
        wait_limit_s: float | None = None,
    ) -> None:
        """Connect now. ``wait_for_broker``: keep retrying (with backoff) until the broker
        answers instead of failing at once (what a board does at boot); ``wait_limit_s``:
        but give up (:class:`DeviceUnreachable`) after this many seconds."""
        import paho.mqtt.client as mqtt

        self.address = address
        self.role = role
        self.description = f"{address} ({role})"
        self._queue: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._connected = threading.Event()
        self._answered = threading.Event()
        self._error: str | None = "not connected yet"
        self._refusal: str | None = None
        self._closed = False
        self.reconnects = 0
        self.device_status: str | None = None
        """The device's retained status (``online``/``offline``; host role; None: never seen)."""
        self._status_topic = address.topic("status")
        client = mqtt.Client(
            mqtt.CallbackAPIVersion.VERSION2,
            client_id=f"robotkit-{role}-{address.robot_id}-{uuid.uuid4().hex[:8]}",
            protocol=mqtt.MQTTv311,
        )
        self._client = client
        client.reconnect_delay_set(min_delay=1, max_delay=8)
        if address.username:
            client.username_pw_set(address.username, address.password)
        if address.tls:
            context = _tls_context(address)
            if not wait_for_broker:
                _probe_tls(address, context, connect_timeout_s)
            client.tls_set_context(context)
            if address.insecure:
                client.tls_insecure_set(True)
        if role == "device":
            client.will_set(address.topic("status"), b"offline", qos=1, retain=True)
        client.on_socket_open = self._on_socket_open
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        try:
            if wait_for_broker:
                client.connect_async(address.host, address.port, keepalive_s)
            else:
                client.connect(address.host, address.port, keepalive_s)
        except ssl.SSLError as error:
            raise DeviceError(f"cannot reach the MQTT broker at {address}: {error}") from None
        except OSError as error:
            raise DeviceUnreachable(f"cannot reach the MQTT broker at {address}: {error}") from None
        client.loop_start()
        limit = wait_limit_s if wait_for_broker else connect_timeout_s
        deadline = None if limit is None else time.monotonic() + limit
        while not self._connected.is_set():
            if self._refusal is not None:
                self.close()
                raise DeviceError(self._refusal)
            if deadline is not None and time.monotonic() > deadline:
                self.close()
                raise DeviceUnreachable(
                    f"the MQTT broker at {address} did not answer within {limit:g} s"
                )
            self._answered.wait(0.05)
            self._answered.clear()

    # -- paho callbacks (network thread) -------------------------------------------------
    def _on_socket_open(self, client: Any, userdata: Any, sock: Any) -> None:
        # A TLS wrapper or a websocket may not take the option: best effort.
        with contextlib.suppress(OSError, AttributeError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _on_connect(
        self, client: Any, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            refusal = f"the MQTT broker at {self.address} refused the connection: {reason_code}"
            if str(reason_code).lower() in ("not authorized", "bad user name or password"):
                refusal += " (check the user name and password in the device URL)"
            self._refusal = refusal
            self._error = refusal
            client.disconnect()  # stop paho retrying with the same wrong credentials
            self._answered.set()
            return
        for name in SUBSCRIBES[self.role]:
            client.subscribe(self.address.topic(name), qos=QOS_OF_TOPIC[name])
        if self.role == "device":
            client.publish(self.address.topic("status"), b"online", qos=1, retain=True)
        if self._connected.is_set():
            self.reconnects += 1
        self._error = None
        self._connected.set()
        self._answered.set()

    def _on_disconnect(
        self, client: Any, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if self._closed:
            return
        if self._refusal is None:
            self._error = f"lost the MQTT broker at {self.address} ({reason_code}); reconnecting"
        self._queue.put(_LOST)

    def _on_message(self, client: Any, userdata: Any, message: Any) -> None:
        if message.topic == self._status_topic:
            self.device_status = bytes(message.payload).decode("utf-8", "replace") or None
        elif message.payload:
            self._queue.put(bytes(message.payload))

    # -- transport interface ----------------------------------------------------------------
    def send(self, packet: bytes) -> None:
        try:
            topic = TOPIC_OF[MessageId(packet[2])]
        except (IndexError, ValueError):
            raise ValueError("not a protocol packet") from None
        self._client.publish(self.address.topic(topic), packet, qos=QOS_OF_TOPIC[topic])

    def publish_raw(self, topic: str, payload: bytes, qos: int = 0) -> None:
        """Publish bytes as they are to ``robotkit/<robot-id>/<topic>`` (tests, tools)."""
        self._client.publish(self.address.topic(topic), payload, qos=qos)

    def receive(self, timeout: float) -> bytes | None:
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            try:
                packet = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return None
            if packet is not _LOST:
                return packet
            if self._error is not None:
                return None

    def link_error(self) -> str | None:
        return self._error

    def close(self) -> None:
        if self._closed:
            return
        if self.role == "device" and self._connected.is_set() and self._error is None:
            info = self._client.publish(self.address.topic("status"), b"offline", 1, True)
            with contextlib.suppress(RuntimeError, ValueError):
                info.wait_for_publish(timeout=1.0)
        self._closed = True
        self._client.disconnect()
        self._client.loop_stop()
