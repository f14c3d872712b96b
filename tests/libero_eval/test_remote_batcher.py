"""When the batcher closes a batch: full, nobody else could join, or max wait since it could have started.

The model here is a real baseline policy behind a gate the test opens, so "the model is busy" is a
state the test controls rather than a timing it hopes for; each chunk carries its request's seed, so
the tests also see that every client gets its own answer.
"""

from __future__ import annotations

import asyncio
import threading

import numpy as np

from libero_eval.policies import ZeroPolicy
from libero_eval.remote.batcher import Batcher
from libero_eval.remote.schema import Item


class GatedPolicy:
    """``ZeroPolicy`` that waits for ``gate`` and writes each item's seed into its chunk."""

    def __init__(self) -> None:
        self.gate, self.sizes, self.inner = threading.Event(), [], ZeroPolicy()
        self.gate.set()

    def predict_action_chunk(self, batch: dict) -> np.ndarray:
        self.gate.wait(60)
        self.sizes.append(len(batch["instruction"]))
        assert batch["images"].shape[1:] == (2, 4, 4, 3) and batch["images"].dtype == np.uint8
        out = self.inner.predict_action_chunk(batch)
        out[..., 0] = np.asarray(batch["noise_seed"], dtype=np.float32)[:, None] / 1000.0
        return out


def item(seed: int) -> Item:
    img = np.full((4, 4, 3), seed % 256, np.uint8)
    return Item(img, img, np.zeros(8, np.float32), "open the drawer", seed)


async def until(condition, seconds: float = 30.0) -> None:
    for _ in range(int(seconds / 0.005)):
        if condition():
            return
        await asyncio.sleep(0.005)
    raise AssertionError("condition not reached")


def test_requests_queued_while_the_model_runs_wait_for_the_clients_it_just_answered():
    """Two groups of clients: b's requests queue (and grow old) while a's batch runs. When the model frees,
    a's clients are about to send again; the batch waits for them and goes full (4), rather than going
    at once with b's 2 and leaving the two groups alternating in half batches for good."""
    policy = GatedPolicy()

    async def main() -> None:
        batcher = Batcher(policy, max_batch=4, max_wait_s=0.5, open_connections=lambda: 4, batching="batched")
        runner = asyncio.create_task(batcher.run())
        policy.gate.clear()
        first = [batcher.submit([item(s)], owner=o) for s, o in ((1, "a1"), (2, "a2"))]
        await until(lambda: batcher.stats["closed_max_wait"] == 1)  # c, d idle: a's 2 waited 0.5 s, then went
        queued = [batcher.submit([item(s)], owner=o) for s, o in ((3, "b1"), (4, "b2"))]
        await asyncio.sleep(0.6)  # b's requests are now older than max_wait
        policy.gate.set()
        await asyncio.gather(*(p.future for p in first))
        again = [batcher.submit([item(s)], owner=o) for s, o in ((5, "a1"), (6, "a2"))]  # a's clients come back
        await asyncio.gather(*(p.future for p in queued + again))
        batcher.close()
        await runner
        assert policy.sizes == [2, 4] and batcher.stats["closed_full"] == 1
        for p in first + queued + again:
            assert p.outputs[0][0, 0] == np.float32(p.items[0].noise_seed / 1000.0) and p.error is None
        assert [p.batch_size for p in queued + again] == [4] * 4

    asyncio.run(main())


def test_a_batch_goes_at_once_when_every_connection_is_waiting():
    """Three connections, three requests: nobody else could send, so no wait (max wait here: 60 s)."""
    policy = GatedPolicy()

    async def main() -> None:
        batcher = Batcher(policy, max_batch=16, max_wait_s=60.0, open_connections=lambda: 3, batching="batched")
        runner = asyncio.create_task(batcher.run())
        pending = [batcher.submit([item(s)], owner=s) for s in range(3)]
        await asyncio.wait_for(asyncio.gather(*(p.future for p in pending)), 30)
        batcher.close()
        await runner
        assert policy.sizes == [3] and batcher.stats["closed_all_waiting"] == 1

    asyncio.run(main())


def test_an_idle_connection_costs_at_most_max_wait_and_a_leaver_frees_its_slot():
    """One idle connection keeps a batch open until max wait; a client that leaves is skipped, and its
    connection no longer counts as one with a request outstanding."""
    policy = GatedPolicy()
    connections = {"n": 2}  # "x" and an idle one

    async def main() -> None:
        batcher = Batcher(policy, max_batch=16, max_wait_s=0.05, open_connections=lambda: connections["n"], batching="batched")
        runner = asyncio.create_task(batcher.run())
        one = batcher.submit([item(1)], owner="x")
        await asyncio.wait_for(one.future, 30)
        assert batcher.stats["closed_max_wait"] == 1 and policy.sizes == [1]
        batcher.max_wait_s = 60.0
        connections["n"] = 1  # the idle one left; "y" comes, sends and leaves before its batch starts:
        stay, leave = batcher.submit([item(2)], owner="x"), batcher.submit([item(3)], owner="y")
        batcher.cancel(leave)
        batcher.notify()  # "x" is now the only connection, and it is waiting: no reason to wait 60 s
        await asyncio.wait_for(stay.future, 30)
        batcher.close()
        await runner
        assert policy.sizes == [1, 1] and batcher.stats["cancelled_items_skipped"] == 1
        assert not leave.future.done() and batcher.stats["closed_all_waiting"] == 1

    asyncio.run(main())


def test_close_answers_what_is_queued_without_waiting_for_more():
    policy = GatedPolicy()

    async def main() -> None:
        batcher = Batcher(policy, max_batch=2, max_wait_s=60.0, open_connections=lambda: 10, batching="batched")
        runner = asyncio.create_task(batcher.run())
        pending = [batcher.submit([item(s), item(s + 100)], owner=s) for s in range(3)]  # 6 items, batches of 2
        batcher.close()
        await asyncio.wait_for(runner, 30)
        assert all(p.future.done() and p.error is None for p in pending) and policy.sizes == [2, 2, 2]
        assert [p.outputs[1][0, 0] for p in pending] == [np.float32((s + 100) / 1000.0) for s in range(3)]

    asyncio.run(main())


def test_the_wait_for_the_clients_just_answered_counts_from_when_their_chunks_went_out():
    """The server calls ``answered`` after writing a chunk reply: a request queued behind a batch then waits
    ``max_wait`` from that moment, not from when the model freed (the replies' writing is not the clients'
    time); with no ``answered`` call it counts from the model freeing, as before."""
    policy = GatedPolicy()
    wait = 0.3

    async def main() -> None:
        batcher = Batcher(policy, max_batch=4, max_wait_s=wait, open_connections=lambda: 4, batching="batched")
        runner = asyncio.create_task(batcher.run())
        policy.gate.clear()
        first = batcher.submit([item(1)], owner="a")
        await until(lambda: batcher.stats["closed_max_wait"] == 1)  # b, c, d idle: a went alone after max wait
        queued = batcher.submit([item(2)], owner="b")
        policy.gate.set()
        await first.future
        freed = asyncio.get_running_loop().time()
        await asyncio.sleep(wait / 2)
        batcher.answered()  # a's reply is out only now
        await queued.future
        waited = asyncio.get_running_loop().time() - freed
        batcher.close()
        await runner
        assert policy.sizes == [1, 1] and batcher.stats["closed_max_wait"] == 2
        assert waited >= 1.4 * wait, waited  # 1.5 max waits after the model freed, not 1

    asyncio.run(main())
