"""Links that carry protocol packets: MQTT (WiFi boards) and serial (USB boards, ptys).

A transport moves whole packets (``robotkit.protocol`` bytes); it neither decodes nor
checks them, so the same device logic runs over either link, and tests inject a real
broker or a pseudo-terminal.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Transport(Protocol):
    """One end of a link to a device (role ``host``) or to a host (role ``device``)."""

    description: str
    """Where the link goes, for error messages (``mqtt 127.0.0.1:1883 robotkit/p-01``)."""

    def send(self, packet: bytes) -> None:
        """Send one packet (the transport picks topic and QoS from its message id)."""
        ...

    def receive(self, timeout: float) -> bytes | None:
        """The next packet that arrived, waiting at most ``timeout`` s; ``None`` if none."""
        ...

    def link_error(self) -> str | None:
        """Why the link is down right now (``None`` while it is up)."""
        ...

    def close(self) -> None:
        """Release the link (sockets, threads, file descriptors)."""
        ...


__all__ = ["Transport"]
