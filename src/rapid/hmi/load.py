"""Concurrent clients for the console: `hammer` opens N connections to 127.0.0.1 at once and has
each GET the main JSON views, measuring every answer (`rapid bench console`, the load test).

One asyncio loop, raw HTTP/1.1 over its own socket per client (a client library would measure
itself): each client connects, then sends its requests one after another on that connection
(keep-alive) and reads each whole answer (status line, headers, `Content-Length` bytes). A client
that gets no answer within `timeout_s` counts as failed, as does any status but 200.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MAIN_VIEWS", "LoadResult", "hammer"]

MAIN_VIEWS = (
    "/api/status",
    "/api/parts",
    "/api/events?limit=100",
    "/api/requests",
    "/api/current",
    "/api/detections",
)
"""The views a page reads (its stream pushes the same data); each client GETs every one."""


@dataclass
class LoadResult:
    """Latencies [s] of every answered request, the failures, and the wall time [s]."""

    clients: int
    requests: int
    latencies_s: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def answered(self) -> int:
        return len(self.latencies_s)

    def percentile(self, q: float) -> float:
        return float(np.percentile(self.latencies_s, q)) if self.latencies_s else float("inf")

    def as_dict(self) -> dict:
        return {
            "clients": self.clients,
            "requests": self.requests,
            "answered": self.answered,
            "failed": len(self.failures),
            "p50_s": round(self.percentile(50), 4),
            "p99_s": round(self.percentile(99), 4),
            "max_s": round(max(self.latencies_s, default=float("inf")), 4),
            "wall_s": round(self.wall_s, 3),
            "first_failures": self.failures[:5],
        }


async def _get(reader, writer, host: str, path: str) -> int:
    writer.write(
        f"GET {path} HTTP/1.1\r\nHost: {host}\r\nAccept: application/json\r\n\r\n".encode()
    )
    await writer.drain()
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = 0
    for line in head.split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            length = int(value.strip())
    await reader.readexactly(length)
    return status


async def _client(port: int, paths: tuple[str, ...], timeout_s: float, start: asyncio.Event,
                  result: LoadResult) -> None:  # fmt: skip
    host = f"127.0.0.1:{port}"
    await start.wait()
    try:
        reader, writer = await asyncio.wait_for(
            asyncio.open_connection("127.0.0.1", port), timeout_s
        )
    except (OSError, TimeoutError) as exc:
        result.failures.extend(f"connect: {type(exc).__name__}" for _ in paths)
        return
    try:
        for path in paths:
            t0 = time.perf_counter()
            try:
                status = await asyncio.wait_for(_get(reader, writer, host, path), timeout_s)
            except (OSError, TimeoutError, asyncio.IncompleteReadError) as exc:
                result.failures.append(f"{path}: {type(exc).__name__}")
                return
            if status != 200:
                result.failures.append(f"{path}: HTTP {status}")
            else:
                result.latencies_s.append(time.perf_counter() - t0)
    finally:
        writer.close()


async def _hammer(port: int, clients: int, paths: tuple[str, ...], timeout_s: float) -> LoadResult:
    result = LoadResult(clients, clients * len(paths))
    start = asyncio.Event()
    tasks = [
        asyncio.create_task(_client(port, paths, timeout_s, start, result)) for _ in range(clients)
    ]
    await asyncio.sleep(0)  # every client waits at the start line
    t0 = time.perf_counter()
    start.set()
    await asyncio.gather(*tasks)
    result.wall_s = time.perf_counter() - t0
    return result


def hammer(
    port: int,
    *,
    clients: int = 200,
    paths: tuple[str, ...] = MAIN_VIEWS,
    timeout_s: float = 30.0,
) -> LoadResult:
    """`clients` concurrent clients on 127.0.0.1:`port`, each GETting `paths` in turn."""
    return asyncio.run(_hammer(port, clients, tuple(paths), timeout_s))
