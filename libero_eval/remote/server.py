"""The websocket policy server: openpi's protocol, batched across clients, robust to bad clients.

Per connection (openpi's protocol): the server sends its metadata (msgpack), then answers each binary
msgpack observation with a binary msgpack reply holding ``actions``. A refused request (garbage
bytes, a missing key, a wrong shape or dtype, NaN) is answered with a text frame ``error: ...``
(what ``openpi_client`` raises as an error) and the connection stays open; a frame over
``max_message_bytes`` is closed by the websocket layer with code 1009. Only this client is affected.
SIGTERM/SIGINT (``request_stop``, safe from any thread or signal handler, and remembered if it comes
before ``serve`` has started): stop accepting, answer every request already received (the batch in
flight included), then close the connections with 1001 and return.
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import threading
import time
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any, Callable

import numpy as np
from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from . import SERVER_BATCHING
from .batcher import Batcher, Pending
from .codec import DecodeError, packb, unpackb
from .schema import ACTIONS_KEY, SEED_KEY, RequestError, metadata, parse_request

log = logging.getLogger(__name__)


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"  # loopback unless told otherwise: a policy server is not for the open network
    port: int = 8000  # 0: any free port (tests)
    max_batch: int = 16
    max_wait_ms: float = 10.0
    max_message_bytes: int = 32 * 2**20
    token: str | None = None  # required as 'Authorization: Api-Key <token>' when set
    seed: int = 0  # noise seeds the server draws for requests that bring none
    drain_timeout_s: float = 60.0
    batching: str = "per_sample"  # one model call per observation (bit-identical chunks) or "batched" (faster)

    def __post_init__(self) -> None:
        if self.max_batch < 1:
            raise ValueError(f"max_batch: expected >= 1, got {self.max_batch}")
        if self.max_wait_ms < 0:
            raise ValueError(f"max_wait_ms: expected >= 0, got {self.max_wait_ms}")
        if self.batching not in SERVER_BATCHING:
            raise ValueError(f"batching {self.batching!r}: expected one of {SERVER_BATCHING}")
        if self.max_message_bytes < 1024:
            raise ValueError(f"max_message_bytes: expected >= 1024, got {self.max_message_bytes}")


class PolicyServer:
    """Serves ``policy.predict_action_chunk`` (any harness policy) to websocket clients."""

    def __init__(self, policy: Any, labels: dict[str, Any], config: ServerConfig, chunk_size: int = 8):
        self.policy, self.config = policy, config
        limits = {"max_message_bytes": config.max_message_bytes, "max_batch": config.max_batch,
                  "max_wait_ms": config.max_wait_ms, "batching": config.batching}
        self.metadata = metadata(labels, chunk_size, limits, config.token is not None)
        self._busy: dict[ServerConnection, bool] = {}  # open connections: True from a message to its reply
        self._rng = np.random.default_rng(config.seed)
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_requested = False
        self.stopping = False
        self.port: int | None = None
        self.batcher: Batcher | None = None
        self.counts: dict[str, int] = {"connections": 0, "refused": 0, "disconnected_waiting": 0,
                                       "replies_dropped": 0, "replies": 0, "auth_rejected": 0}

    # ------------------------------------------------------------------ lifecycle
    def request_stop(self) -> None:
        """Thread- and signal-safe: finish what was received, then exit ``serve``. A request that comes
        before ``serve`` has its loop is remembered (``serve`` then stops as soon as it is up)."""
        self._stop_requested = True
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None:
            try:
                loop.call_soon_threadsafe(stop.set)
            except RuntimeError:  # the loop has already closed: serve has returned
                pass

    def stats(self) -> dict[str, int]:
        out = dict(self.counts)
        if self.batcher is not None:
            out.update(self.batcher.stats)
        return out

    async def serve(self, ready: Callable[[int], None] | None = None) -> None:
        self._stop = asyncio.Event()
        self._loop = asyncio.get_running_loop()
        if self._stop_requested:  # a stop that came before the loop existed
            self._stop.set()
        self.batcher = Batcher(self.policy, self.config.max_batch, self.config.max_wait_ms / 1000.0,
                               open_connections=lambda: len(self._busy), batching=self.config.batching)
        async with serve(self._handle, self.config.host, self.config.port, compression=None,
                         max_size=self.config.max_message_bytes, process_request=self._check_request) as server:
            self.port = server.sockets[0].getsockname()[1]
            batching = asyncio.create_task(self.batcher.run())
            log.info("serving %s on ws://%s:%d", self.metadata["policy"].get("policy_id"), self.config.host, self.port)
            if ready is not None:
                ready(self.port)
            await self._stop.wait()
            log.info("stopping: answering the requests already received, then closing")
            self.stopping = True
            self.batcher.close()
            await batching
            deadline = time.monotonic() + self.config.drain_timeout_s
            while any(self._busy.values()) and time.monotonic() < deadline:  # replies being sent
                await asyncio.sleep(0.01)
            server.close(close_connections=True, reason="server shutting down")
            await server.wait_closed()
        log.info("stopped: %s", self.stats())

    # ------------------------------------------------------------------ connections
    def _check_request(self, connection: ServerConnection, request: Any) -> Any:
        if self.stopping:
            return connection.respond(HTTPStatus.SERVICE_UNAVAILABLE, "policy server is shutting down\n")
        if self.config.token is None:
            return None
        given = request.headers.get("Authorization", "")
        for scheme in ("Api-Key ", "Bearer "):
            if given.startswith(scheme) and hmac.compare_digest(given[len(scheme):].encode(), self.config.token.encode()):
                return None
        self.counts["auth_rejected"] += 1
        return connection.respond(HTTPStatus.UNAUTHORIZED, "missing or wrong token (header 'Authorization: Api-Key <token>')\n")

    async def _handle(self, ws: ServerConnection) -> None:
        self.counts["connections"] += 1
        self._busy[ws] = False
        self.batcher.notify()
        closed = asyncio.ensure_future(ws.wait_closed())  # one watcher per connection, not per request
        try:
            await ws.send(packb(self.metadata))
            async for message in ws:
                self._busy[ws] = True
                try:
                    reply = await self._answer(ws, message, closed)
                    if reply is None:
                        return
                    try:
                        await ws.send(reply)
                        self.counts["replies"] += 1
                        if isinstance(reply, bytes):  # chunks (an error reply is text)
                            self.batcher.answered()
                    except ConnectionClosed:
                        self.counts["replies_dropped"] += 1
                        return
                finally:
                    self._busy[ws] = False
        except ConnectionClosed:
            pass
        finally:
            closed.cancel()
            self._busy.pop(ws, None)
            self.batcher.notify()  # one fewer client that could join: a waiting batch may now be complete

    def _draw_seed(self) -> int:
        return int(self._rng.integers(0, 2**31 - 1))

    async def _answer(self, ws: ServerConnection, message: Any, closed: asyncio.Future) -> bytes | str | None:
        """The reply to one message: packed chunks, an ``error: ...`` text, or None (client left)."""
        if self.stopping:
            return "error: the policy server is shutting down"
        if isinstance(message, str):
            self.counts["refused"] += 1
            return "error: expected a binary msgpack message, got a text frame"
        try:
            items, batched = parse_request(unpackb(message), self._draw_seed)
        except (DecodeError, RequestError) as err:
            self.counts["refused"] += 1
            log.info("refused a request from %s: %s", ws.remote_address, err)
            return f"error: {err}"
        pending = self.batcher.submit(items, owner=ws)
        await asyncio.wait({pending.future, closed}, return_when=asyncio.FIRST_COMPLETED)
        if not pending.future.done():
            self.batcher.cancel(pending)
            self.counts["disconnected_waiting"] += 1
            return None
        if pending.error is not None:
            return f"error: {pending.error}"
        return packb(_reply(pending, batched))


def _reply(p: Pending, batched: bool) -> dict[str, Any]:
    timing = {"infer_ms": 1000.0 * p.infer_s, "queue_ms": 1000.0 * ((p.started or p.arrived) - p.arrived),
              "batch_size": p.batch_size}
    seeds = [it.noise_seed for it in p.items]
    if batched:
        return {ACTIONS_KEY: np.stack(p.outputs), SEED_KEY: seeds, "server_timing": timing}
    return {ACTIONS_KEY: p.outputs[0], SEED_KEY: seeds[0], "server_timing": timing}


class ServerThread:
    """A server on its own event loop in a background thread (tests, benchmarks, notebooks)."""

    def __init__(self, server: PolicyServer):
        self.server = server
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="policy-server", daemon=True)

    def _main(self) -> None:
        try:
            asyncio.run(self.server.serve(ready=lambda port: self._ready.set()))
        except BaseException as err:  # surfaced by __enter__/__exit__
            self._error = err
            self._ready.set()

    @property
    def url(self) -> str:
        return f"ws://{self.server.config.host}:{self.server.port}"

    def __enter__(self) -> "ServerThread":
        self._thread.start()
        self._ready.wait(60)
        if self._error is not None:
            raise RuntimeError(f"policy server failed to start: {self._error}") from self._error
        return self

    def __exit__(self, *exc: Any) -> None:
        self.server.request_stop()
        self._thread.join(120)
        if self._error is not None:
            raise RuntimeError(f"policy server failed: {self._error}") from self._error
