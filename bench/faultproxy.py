"""A small TCP fault proxy on loopback, for bench/soak.py (this kernel has no netem).

It listens on 127.0.0.1 and forwards each connection to a port on 127.0.0.1 (the broker),
in both directions, holding each chunk for a delay with jitter (order kept: a chunk never
overtakes the one before it). :meth:`FaultProxy.stall` holds every connection's traffic,
both ways, for a while (what was sent is delivered after it, as TCP does after a stall);
:meth:`FaultProxy.drop` resets a connection (an RST, as a lost WiFi association or a NAT
timeout ends one). A connection is labelled by the MQTT client id in its first bytes
(``robotkit-host-…`` or ``robotkit-device-…``). Its asyncio loop runs on one thread;
everything it opens it closes on :meth:`FaultProxy.close`.

Run on its own, it puts a degraded link in front of any broker, for trying a trainer or a
served twin through it by hand (Ctrl-C stops it and prints what it forwarded):

    python bench/faultproxy.py --listen 1884 --to 1883 --delay-ms 5 --jitter-ms 5
    robotkit sim-device pendulum --mqtt mqtt://127.0.0.1:1884/pendulum-01
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import random
import threading
import time
from dataclasses import dataclass, field

LOOPBACK = "127.0.0.1"
CHUNK = 65536


@dataclass
class Connection:
    """One proxied connection: the client's side and the broker's."""

    number: int
    client: asyncio.StreamWriter
    upstream: asyncio.StreamWriter
    label: str = "?"
    tasks: list[asyncio.Task[None]] = field(default_factory=list)

    def abort(self) -> None:
        for writer in (self.client, self.upstream):
            with contextlib.suppress(Exception):
                writer.transport.abort()


@dataclass
class ProxyStats:
    connections: int = 0
    refused: int = 0
    """Connections the proxy accepted but could not forward (the broker was down)."""
    dropped: int = 0
    stalls: int = 0
    chunks: int = 0
    bytes: int = 0


class FaultProxy:
    """``listen_port`` -> ``target_port`` on loopback, ``delay_s`` ± ``jitter_s`` each way."""

    def __init__(
        self,
        listen_port: int,
        target_port: int,
        delay_s: float = 0.005,
        jitter_s: float = 0.005,
        seed: int = 0,
    ) -> None:
        self.listen_port = listen_port
        self.target_port = target_port
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self.random = random.Random(seed)
        self.stats = ProxyStats()
        self.connections: dict[int, Connection] = {}
        self._stall_until = 0.0
        self._loop = asyncio.new_event_loop()
        self._server: asyncio.Server | None = None
        self._thread = threading.Thread(target=self._run, name="faultproxy", daemon=True)
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # -- the thread's side ------------------------------------------------------------------
    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(
                asyncio.start_server(self._handle, LOOPBACK, self.listen_port)
            )
        except BaseException as error:  # the caller reads it
            self._error = error
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()
        # closing: every connection, then the server
        for connection in list(self.connections.values()):
            connection.abort()
            for task in connection.tasks:
                task.cancel()
        self._server.close()
        with contextlib.suppress(Exception):
            self._loop.run_until_complete(asyncio.wait_for(self._server.wait_closed(), timeout=2.0))
        pending = [task for task in asyncio.all_tasks(self._loop) if not task.done()]
        for task in pending:
            task.cancel()
        if pending:
            with contextlib.suppress(Exception):
                self._loop.run_until_complete(asyncio.wait(pending, timeout=2.0))
        self._loop.close()

    async def _handle(
        self, client_reader: asyncio.StreamReader, client: asyncio.StreamWriter
    ) -> None:
        try:
            upstream_reader, upstream = await asyncio.wait_for(
                asyncio.open_connection(LOOPBACK, self.target_port), timeout=2.0
            )
        except (OSError, asyncio.TimeoutError):
            self.stats.refused += 1
            client.transport.abort()
            return
        self.stats.connections += 1
        number = self.stats.connections
        connection = Connection(number, client, upstream)
        self.connections[number] = connection
        up = asyncio.create_task(self._pump(client_reader, upstream, connection, labels=True))
        down = asyncio.create_task(self._pump(upstream_reader, client, connection, labels=False))
        connection.tasks = [up, down]
        try:
            await asyncio.wait(connection.tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            connection.abort()
            for task in connection.tasks:
                task.cancel()
            self.connections.pop(number, None)

    async def _pump(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        connection: Connection,
        labels: bool,
    ) -> None:
        """Read chunks as they come; write each after its delay, in order."""
        held: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()
        sender = asyncio.create_task(self._send(held, writer))
        last_release = 0.0
        try:
            while True:
                data = await reader.read(CHUNK)
                if not data:
                    break
                if labels and connection.label == "?":
                    for label in ("host", "device"):
                        if f"robotkit-{label}-".encode() in data:
                            connection.label = label
                delay = self.delay_s + self.random.uniform(-self.jitter_s, self.jitter_s)
                release = max(last_release, time.monotonic() + max(0.0, delay))
                last_release = release
                self.stats.chunks += 1
                self.stats.bytes += len(data)
                held.put_nowait((release, data))
                if sender.done():
                    break
            # the sender delivers what is held (bounded: the queue only shrinks now)
            held.put_nowait((0.0, b""))
            await asyncio.wait_for(sender, timeout=5.0)
        except (OSError, asyncio.TimeoutError, asyncio.IncompleteReadError):
            pass
        finally:
            sender.cancel()

    async def _send(
        self, held: asyncio.Queue[tuple[float, bytes]], writer: asyncio.StreamWriter
    ) -> None:
        while True:
            release, data = await held.get()
            if not data:
                return
            for _ in range(1000):  # a stall may be extended while we wait: bounded re-checks
                wait = max(release, self._stall_until) - time.monotonic()
                if wait <= 0:
                    break
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()

    # -- the caller's side ------------------------------------------------------------------
    def start(self) -> FaultProxy:
        self._thread.start()
        self._ready.wait(timeout=10.0)
        if self._error is not None:
            raise RuntimeError(
                f"the fault proxy cannot listen on {self.listen_port}: {self._error}"
            )
        return self

    def stall(self, seconds: float) -> None:
        """Hold all traffic, both ways, for ``seconds`` from now."""

        def hold() -> None:
            self.stats.stalls += 1
            self._stall_until = max(self._stall_until, time.monotonic() + seconds)

        self._loop.call_soon_threadsafe(hold)

    def drop(self, label: str) -> int:
        """Reset every connection labelled ``label`` (``host``, ``device``); how many."""
        done = threading.Event()
        count = [0]

        def reset() -> None:
            for connection in list(self.connections.values()):
                if connection.label == label:
                    connection.abort()
                    count[0] += 1
            self.stats.dropped += count[0]
            done.set()

        self._loop.call_soon_threadsafe(reset)
        done.wait(timeout=5.0)
        return count[0]

    def labels(self) -> list[str]:
        return [connection.label for connection in list(self.connections.values())]

    def close(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=10.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--listen", type=int, required=True, help="port to listen on (loopback)")
    parser.add_argument("--to", type=int, required=True, help="the broker's port (loopback)")
    parser.add_argument("--delay-ms", type=float, default=5.0, help="held per chunk, each way")
    parser.add_argument("--jitter-ms", type=float, default=5.0, help="± uniform on the delay")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    proxy = FaultProxy(args.listen, args.to, args.delay_ms / 1e3, args.jitter_ms / 1e3, args.seed)
    proxy.start()
    print(
        f"fault proxy: {LOOPBACK}:{args.listen} -> {LOOPBACK}:{args.to}, "
        f"{args.delay_ms:g} ± {args.jitter_ms:g} ms each way; Ctrl-C stops it",
        flush=True,
    )
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        proxy.close()
        print(f"fault proxy: {proxy.stats}", flush=True)


if __name__ == "__main__":
    main()
