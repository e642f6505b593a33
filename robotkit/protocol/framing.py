"""CRC-16/CCITT-FALSE and COBS: the checksum of every packet and the serial line's framing."""

from __future__ import annotations

import binascii


def crc16(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor).

    ``crc16(b"123456789") == 0x29B1``. ``binascii.crc_hqx`` is this CRC in C (about 50
    times faster than a table loop in Python: every packet is checked twice, and a policy
    upload is thousands of packets); tests/test_protocol.py checks it against the bitwise
    definition.
    """
    return binascii.crc_hqx(data, crc)


class CobsError(ValueError):
    """A frame that is not valid COBS."""


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (the result holds no zero byte; the caller appends 0x00)."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(frame: bytes) -> bytes:
    """Invert :func:`cobs_encode` (``frame`` without its 0x00 delimiter)."""
    out = bytearray()
    index = 0
    length = len(frame)
    while index < length:
        code = frame[index]
        if code == 0:
            raise CobsError("zero byte inside a COBS frame")
        end = index + code
        if end > length:
            raise CobsError("COBS block runs past the end of the frame")
        block = frame[index + 1 : end]
        if 0 in block:
            raise CobsError("zero byte inside a COBS frame")
        out += block
        index = end
        if code != 255 and index < length:
            out.append(0)
    return bytes(out)


class FrameSplitter:
    """Cuts a byte stream into frames at 0x00 delimiters; drops frames grown too long.

    Garbage costs at most the frame it lands in: the splitter starts afresh at the next 0x00.
    """

    def __init__(self, max_frame: int) -> None:
        self.max_frame = max_frame
        self._buffer = bytearray()
        self._overflowing = False
        self.oversized = 0
        """Frames dropped because they grew past ``max_frame`` before a delimiter."""

    def feed(self, data: bytes) -> list[bytes]:
        """Frames completed by ``data`` (without delimiters; empty frames skipped)."""
        frames: list[bytes] = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            chunk = data[start:] if end < 0 else data[start:end]
            if not self._overflowing:
                self._buffer += chunk
                if len(self._buffer) > self.max_frame:
                    self._overflowing = True
                    self.oversized += 1
                    self._buffer.clear()
            if end < 0:
                return frames
            if not self._overflowing and self._buffer:
                frames.append(bytes(self._buffer))
            self._buffer.clear()
            self._overflowing = False
            start = end + 1
