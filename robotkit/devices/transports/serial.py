"""Serial link: each packet COBS-encoded, then a 0x00 delimiter (docs/protocol.md).

The host opens a port with pyserial (``serial:///dev/ttyACM0``); ``robotkit sim-device
--serial`` serves the twin on the master side of a pseudo-terminal. Reading is done in the
caller's thread with ``select``, so no thread sits between the line and the control loop.
"""

from __future__ import annotations

import os
import select
import time
from collections import Counter, deque
from typing import Protocol

from robotkit.protocol.framing import CobsError, FrameSplitter, cobs_decode, cobs_encode
from robotkit.protocol.messages import MAX_PACKET

MAX_FRAME = MAX_PACKET + MAX_PACKET // 254 + 1
"""Longest COBS encoding of a packet (157 bytes)."""

BAUD_RATE = 921_600


class ByteStream(Protocol):
    """A byte pipe with a file descriptor to wait on."""

    def fileno(self) -> int: ...

    def read_available(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class FdStream:
    """A raw file descriptor (the master side of a pty)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        os.set_blocking(fd, False)

    def fileno(self) -> int:
        return self.fd

    def read_available(self) -> bytes:
        try:
            return os.read(self.fd, 4096)
        except BlockingIOError:
            return b""
        except OSError:  # EIO: nobody holds the other side open
            return b""

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                written = os.write(self.fd, view)
            except BlockingIOError:
                select.select([], [self.fd], [], 0.05)
                continue
            view = view[written:]

    def close(self) -> None:
        os.close(self.fd)


class PySerialStream:
    """A port opened by pyserial (raw mode, 8N1)."""

    def __init__(self, path: str, baud_rate: int = BAUD_RATE) -> None:
        import serial

        try:
            self.port = serial.Serial(path, baud_rate, timeout=0, write_timeout=1.0)
        except serial.SerialException as error:
            raise OSError(f"cannot open serial port {path}: {error}") from error

    def fileno(self) -> int:
        return int(self.port.fileno())

    def read_available(self) -> bytes:
        import serial

        try:
            data: bytes = self.port.read(max(1, self.port.in_waiting))
        except serial.SerialException as error:  # unplugged
            raise OSError(str(error)) from error
        return data

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def close(self) -> None:
        self.port.close()


class SerialFramer:
    """COBS framing and resynchronisation; counts what it had to drop."""

    def __init__(self) -> None:
        self._splitter = FrameSplitter(MAX_FRAME)
        self.dropped: Counter[str] = Counter(bad_cobs=0)

    @property
    def rejected_total(self) -> int:
        return self.dropped["bad_cobs"] + self._splitter.oversized

    def counts(self) -> dict[str, int]:
        return {"bad_cobs": self.dropped["bad_cobs"], "oversized_frame": self._splitter.oversized}

    @staticmethod
    def frame(packet: bytes) -> bytes:
        return cobs_encode(packet) + b"\x00"

    def feed(self, data: bytes) -> list[bytes]:
        """Packets completed by ``data`` (their CRC is the codec's to check)."""
        packets = []
        for frame in self._splitter.feed(data):
            try:
                packets.append(cobs_decode(frame))
            except CobsError:
                self.dropped["bad_cobs"] += 1
        return packets


class SerialTransport:
    """Packets over a serial line or pty."""

    def __init__(self, stream: ByteStream, description: str) -> None:
        self.stream = stream
        self.description = description
        self.framer = SerialFramer()
        self._pending: deque[bytes] = deque()
        self._closed = False
        self._error: str | None = None

    @classmethod
    def open(cls, path: str, baud_rate: int = BAUD_RATE) -> SerialTransport:
        return cls(PySerialStream(path, baud_rate), f"serial {path}")

    def send(self, packet: bytes) -> None:
        try:
            self.stream.write(self.framer.frame(packet))
        except OSError as error:
            self._error = f"write failed: {error}"

    def receive(self, timeout: float) -> bytes | None:
        deadline = time.monotonic() + max(0.0, timeout)
        while not self._pending:
            remaining = deadline - time.monotonic()
            try:
                ready, _, _ = select.select([self.stream.fileno()], [], [], max(0.0, remaining))
            except (OSError, ValueError) as error:
                self._error = f"read failed: {error}"
                return None
            if ready:
                try:
                    data = self.stream.read_available()
                except OSError as error:
                    self._error = f"read failed: {error}"
                    return None
                if data:
                    self._pending.extend(self.framer.feed(data))
                    continue
                time.sleep(min(0.001, max(0.0, remaining)))  # EIO/HUP: peer gone, do not spin
            if remaining <= 0:
                return None
        return self._pending.popleft()

    def link_error(self) -> str | None:
        return self._error

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.stream.close()


class PtyEndpoint:
    """A pseudo-terminal whose slave path a host opens as its serial port."""

    def __init__(self) -> None:
        import tty

        self.master_fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)  # no echo, no line discipline, before anyone writes
        self.path = os.ttyname(self.slave_fd)

    def transport(self) -> SerialTransport:
        return SerialTransport(_PtyMaster(self), f"pty {self.path}")


class _PtyMaster(FdStream):
    """The master fd; closing it also closes the slave fd the endpoint held open."""

    def __init__(self, endpoint: PtyEndpoint) -> None:
        super().__init__(endpoint.master_fd)
        self.endpoint = endpoint

    def close(self) -> None:
        super().close()
        os.close(self.endpoint.slave_fd)
