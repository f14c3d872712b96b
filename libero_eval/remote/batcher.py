"""Gathers concurrent requests into one ``predict_action_chunk`` call (asyncio side, one model thread).

When is a batch closed? As soon as it is full (``max_batch`` items); or no open connection could add
to it (every connection already has a request queued or in the model: openpi's protocol is one
request, one reply, so waiting longer gains nothing); or ``max_wait_s`` has passed since the batch
could first have started: since its oldest request if the model was free then, else since the model
became free and the chunks it computed were sent (``answered``: the clients cannot send again before
their reply is out, and writing 16 replies takes the event loop a few ms that are not the clients').
The last clause is what keeps batches full under load. Counted from the oldest request
alone, the requests that queued while the model ran are already "late" when it frees and go at once
as a partial batch, while the clients of the batch just answered are a few ms from sending again; N
closed-loop clients then settle into two alternating half batches for good (measured: 16 clients,
batches of 8 + 8, the l1 policy at 0.4 of its in-process batch-16 throughput). Counted from the
moment the model frees, a request is never delayed more than ``max_wait_s`` beyond what the busy
model forces anyway, and those clients rejoin: one batch of 16.

Each item keeps its own noise seed, so a batched chunk equals the unbatched one as far as the
policy's per-sample generators make it so: not bit for bit, since the kernels' reduction order depends on
the batch (measured on the tiny CPU policies: 64 of 64 chunks computed in batches of 16 differ from the
same request alone, by up to 1.3e-6 for l1 and 2.4e-7 for lie). ``batching="per_sample"`` (the default,
as the harness's) makes one model call per item of a gathered batch: every chunk is then bit-identical to
the same request sent alone (0 of 64 differ). The model runs in one worker thread; the event loop keeps
reading, decoding and checking the next requests meanwhile (that work is done once per request in
``schema.parse_request``; the images are copied only once, into the batch array, in the model
thread). A request whose client went away before its batch started is dropped from the queue. If a
batch raises, its items are retried one by one, so one bad item fails only its own request.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter, deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Hashable

import numpy as np

from ..protocol import validate_chunk
from . import SERVER_BATCHING
from .schema import Item

log = logging.getLogger(__name__)


@dataclass
class Pending:
    """One request (one or several items) waiting for its chunks."""

    items: list[Item]
    future: asyncio.Future
    owner: Hashable = None  # the connection: it sends nothing new until this is answered
    arrived: float = field(default_factory=time.perf_counter)
    outputs: list[np.ndarray | None] = field(default_factory=list)
    error: str | None = None
    cancelled: bool = False
    started: float | None = None
    infer_s: float = 0.0
    batch_size: int = 0
    released: bool = False  # no longer counted as its connection's outstanding request

    def __post_init__(self) -> None:
        self.outputs = [None] * len(self.items)
        self.remaining = len(self.items)


class Batcher:
    """``submit`` from connection handlers, ``run`` as one task; ``open_connections`` counts the clients
    that could still send (the server's open connections)."""

    def __init__(self, policy: Any, max_batch: int, max_wait_s: float, open_connections: Callable[[], int],
                 batching: str = "per_sample"):
        if max_batch < 1 or max_wait_s < 0:
            raise ValueError(f"batcher: need max_batch >= 1 and max_wait >= 0, got {max_batch}, {max_wait_s}")
        if batching not in SERVER_BATCHING:
            raise ValueError(f"batching {batching!r}: expected one of {SERVER_BATCHING}")
        self.policy, self.max_batch, self.max_wait_s, self.batching = policy, max_batch, max_wait_s, batching
        self.open_connections = open_connections
        self.queue: deque[tuple[Pending, int]] = deque()
        self.stats: Counter = Counter()
        self._owners: Counter = Counter()  # connections with a request queued or in the model
        self._event = asyncio.Event()
        self._closing = False
        self._model_free_at = time.perf_counter()
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="policy")

    # ------------------------------------------------------------------ the connection side
    def submit(self, items: list[Item], owner: Hashable = None) -> Pending:
        p = Pending(items, asyncio.get_running_loop().create_future(), owner)
        self.queue.extend((p, i) for i in range(len(items)))
        self._owners[owner] += 1
        self.stats["requests"] += 1
        self._event.set()
        return p

    def cancel(self, p: Pending) -> None:
        """The client went away: its queued items are skipped; a running batch finishes regardless."""
        if not p.cancelled and not p.future.done():
            p.cancelled = True
            self._release(p)
        self._event.set()

    def answered(self) -> None:
        """A client's chunks have just been sent (called by the server after the write): it may send again
        from now, so a batch that could take it waits ``max_wait_s`` from here. Only chunk replies count
        (they follow a finished batch), so no client can keep a batch waiting by sending bad requests."""
        self._model_free_at = max(self._model_free_at, time.perf_counter())

    def notify(self) -> None:
        """A connection opened or closed: a waiting batch may now be complete."""
        self._event.set()

    def close(self) -> None:
        """Finish what is queued (without waiting for more), then ``run`` returns."""
        self._closing = True
        self._event.set()

    def _release(self, p: Pending) -> None:
        if p.released:
            return
        p.released = True
        self._owners[p.owner] -= 1
        if self._owners[p.owner] <= 0:
            del self._owners[p.owner]

    # ------------------------------------------------------------------ the batching loop
    def _live(self) -> int:
        """Queued items whose client is still there; drops (and counts) the others."""
        if any(p.cancelled for p, _ in self.queue):
            before = len(self.queue)
            self.queue = deque((p, i) for p, i in self.queue if not p.cancelled)
            self.stats["cancelled_items_skipped"] += before - len(self.queue)
        return len(self.queue)

    def _could_grow(self) -> bool:
        """Some open connection has no request queued or running, so it may send one."""
        return self.open_connections() > len(self._owners)

    async def _wait(self, seconds: float | None) -> bool:
        """Until something changes (True) or ``seconds`` pass (False)."""
        self._event.clear()
        if seconds is None:
            await self._event.wait()
            return True
        try:
            await asyncio.wait_for(self._event.wait(), seconds)
            return True
        except (TimeoutError, asyncio.TimeoutError):
            return False

    async def _gather(self) -> str:
        """Wait, within the deadline, until the batch is full or nobody else could join; says why it closed."""
        while True:
            n = self._live()
            if n == 0:
                return "empty"
            deadline = max(self.queue[0][0].arrived, self._model_free_at) + self.max_wait_s
            if n >= self.max_batch:
                return "full"
            if self._closing:
                return "closing"
            if not self._could_grow():
                return "all_waiting"
            left = deadline - time.perf_counter()
            if left <= 0:
                return "max_wait"
            await self._wait(left)  # then look again: the deadline may have moved (``answered``)

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            while True:
                if not self._live():
                    if self._closing:
                        return
                    await self._wait(None)
                    continue
                why = await self._gather()
                batch = self._take()
                if not batch:
                    continue
                self.stats[f"closed_{why}"] += 1
                t0 = time.perf_counter()
                for p, _ in batch:
                    p.started = p.started or t0
                try:
                    results = await loop.run_in_executor(self._executor, self._compute, [p.items[i] for p, i in batch])
                finally:
                    self._model_free_at = time.perf_counter()
                self._deliver(batch, results, self._model_free_at - t0)
        finally:
            self._executor.shutdown(wait=False)

    def _take(self) -> list[tuple[Pending, int]]:
        """Up to ``max_batch`` live items whose images stack with the oldest one's, in arrival order."""
        self._live()
        batch, rest, key = [], deque(), None
        while self.queue:
            p, i = self.queue.popleft()
            k = p.items[i].group_key
            if key is None:
                key = k
            if k == key and len(batch) < self.max_batch:
                batch.append((p, i))
            else:
                rest.append((p, i))
        self.queue = rest
        return batch

    # ------------------------------------------------------------------ the model thread
    def _compute(self, items: list[Item]) -> list[np.ndarray | Exception]:
        """In the model thread: one call for the whole batch (one per item if the batch fails), or one
        call per item (``per_sample``; the ``batches`` counter then counts model calls)."""
        log.debug("batch of %d started", len(items))
        if self.batching == "per_sample" and len(items) > 1:
            return [self._compute([item])[0] for item in items]
        try:
            return list(self._call(items))
        except Exception as err:
            if len(items) == 1:
                return [err]
            log.warning("a batch of %d failed (%s: %s); retrying its items one by one", len(items),
                        type(err).__name__, err)
            self.stats["batches_split"] += 1
            out: list[np.ndarray | Exception] = []
            for item in items:
                try:
                    out.append(self._call([item])[0])
                except Exception as one:
                    out.append(one)
            return out

    def _call(self, items: list[Item]) -> np.ndarray:
        images = np.empty((len(items), *items[0].group_key), dtype=np.uint8)
        for j, it in enumerate(items):  # the only copy of the request's pixels (flips happen here too)
            images[j, 0], images[j, 1] = it.image, it.wrist
        batch = {
            "images": images,
            "proprio": np.stack([it.proprio for it in items]),
            "instruction": [it.instruction for it in items],
            "noise_seed": [it.noise_seed for it in items],
        }
        chunks = validate_chunk(self.policy.predict_action_chunk(batch), len(items))
        self.stats["batches"] += 1
        self.stats["items"] += len(items)
        return chunks.astype(np.float32)

    # ------------------------------------------------------------------ back on the event loop
    def _deliver(self, batch: list[tuple[Pending, int]], results: list, seconds: float) -> None:
        for (p, i), res in zip(batch, results):
            p.infer_s, p.batch_size = max(p.infer_s, seconds), max(p.batch_size, len(batch))
            if isinstance(res, Exception):
                p.error = p.error or f"policy error: {type(res).__name__}: {res}"
            else:
                p.outputs[i] = res
            p.remaining -= 1
            if p.remaining == 0 and not p.future.done():
                self._release(p)
                p.future.set_result(None)
