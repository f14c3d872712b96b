"""The policy server against the real ``openpi_client`` (tiny real policies on loopback).

Correct chunks, batching across clients, and the fault table: every bad message gets an error
reply to its own client while the others keep being served.
"""

from __future__ import annotations

import re
import threading
import time

import msgpack
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from libero_eval.policies import ZeroPolicy
from libero_eval.remote.codec import packb, unpackb
from tests.libero_eval.serving_helpers import in_process, observation, serve_in_thread, tiny_policy

openpi = pytest.importorskip("openpi_client.websocket_client_policy")
from openpi_client.action_chunk_broker import ActionChunkBroker  # noqa: E402

Client = openpi.WebsocketClientPolicy


@pytest.mark.parametrize("head", ["l1", "lie"])
def test_openpi_client_gets_the_chunk_predict_action_chunk_gives(head):
    policy = tiny_policy(head)
    rng = np.random.default_rng(0)
    with serve_in_thread(policy) as srv:
        client = Client(srv.url)
        meta = client.get_server_metadata()
        assert meta["policy"]["policy_id"] == "tiny" and meta["policy"]["head"] == head
        assert meta["action"]["key"] == "actions" and meta["action"]["shape"] == [8, 7]
        assert set(meta["observation"]) >= {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
        for seed in (0, 1, 2**40):
            obs = observation(rng, seed)
            reply = client.infer(obs)
            assert reply["actions"].dtype == np.float32 and reply["actions"].shape == (8, 7)
            np.testing.assert_array_equal(reply["actions"], in_process(policy, obs))
            assert reply["noise_seed"] == seed and reply["server_timing"]["batch_size"] == 1
        # the broker hands the chunk out one action at a time and asks again after 8
        obs = observation(rng, 5)
        want = in_process(policy, obs)
        broker = ActionChunkBroker(client, action_horizon=8)
        steps = [broker.infer(obs)["actions"] for _ in range(9)]
        np.testing.assert_array_equal(np.stack(steps[:8]), want)
        np.testing.assert_array_equal(steps[8], want[0])  # a new chunk: same inputs and seed
        assert srv.server.stats()["items"] == 5


def test_raw_frames_plain_lists_and_a_missing_seed_are_understood():
    policy = tiny_policy("lie")
    rng = np.random.default_rng(3)
    with serve_in_thread(policy) as srv:
        client = Client(srv.url)
        obs = observation(rng, 11)
        raw = {**obs, "image_orientation": "libero_raw",
               "observation/image": np.ascontiguousarray(obs["observation/image"][::-1, ::-1]),
               "observation/wrist_image": np.ascontiguousarray(obs["observation/wrist_image"][::-1, ::-1])}
        np.testing.assert_array_equal(client.infer(raw)["actions"], in_process(policy, obs))
        plain = {**obs, "observation/state": obs["observation/state"].tolist(), "noise_seed": np.array(11)}
        np.testing.assert_array_equal(client.infer(plain)["actions"], in_process(policy, obs))  # list, 0-d seed
        unseeded = {k: v for k, v in obs.items() if k != "noise_seed"}
        reply = client.infer(unseeded)
        drawn = int(reply["noise_seed"])
        np.testing.assert_array_equal(reply["actions"], in_process(policy, {**obs, "noise_seed": drawn}))


def test_a_batched_request_returns_one_chunk_per_observation():
    policy = tiny_policy("lie")
    rng = np.random.default_rng(4)
    obs = [observation(rng, 20 + i) for i in range(3)]
    msg = {k: np.stack([o[k] for o in obs]) for k in ("observation/image", "observation/wrist_image", "observation/state")}
    msg.update(prompt=[o["prompt"] for o in obs], noise_seed=[o["noise_seed"] for o in obs])
    with serve_in_thread(policy) as srv:
        reply = Client(srv.url).infer(msg)
    assert reply["actions"].shape == (3, 8, 7) and list(reply["noise_seed"]) == [20, 21, 22]
    for i, o in enumerate(obs):  # one batch of 3 vs three batches of 1: equal up to float32 reordering
        np.testing.assert_allclose(reply["actions"][i], in_process(policy, o), atol=1e-5)


def _bad_requests(rng) -> dict[str, tuple[dict, str]]:
    good = observation(rng, 1)
    cases = {
        "missing key": ({k: v for k, v in good.items() if k != "observation/state"}, "missing key"),
        "wrong shape": ({**good, "observation/state": np.zeros(7, np.float32)}, "expected shape (8,)"),
        "wrong image shape": ({**good, "observation/image": np.zeros((8, 8), np.uint8)}, "(H, W, 3)"),
        "wrong dtype": ({**good, "observation/image": good["observation/image"].astype(np.float32)}, "dtype uint8"),
        "NaN": ({**good, "observation/state": np.full(8, np.nan, np.float32)}, "NaN"),
        "bad seed": ({**good, "noise_seed": -3}, "integers in"),
        "empty prompt": ({**good, "prompt": " "}, "instruction string"),
        "images differ": ({**good, "observation/wrist_image": np.zeros((32, 32, 3), np.uint8)}, "equal shapes"),
    }
    return cases


def test_every_malformed_request_gets_its_error_and_the_connection_goes_on():
    policy = tiny_policy("l1")
    rng = np.random.default_rng(5)
    with serve_in_thread(policy) as srv:
        client = Client(srv.url)
        for name, (msg, words) in _bad_requests(rng).items():
            with pytest.raises(RuntimeError, match=re.escape(words)):
                client.infer(msg)
            obs = observation(rng, 2)  # the same connection is still served, correctly
            np.testing.assert_array_equal(client.infer(obs)["actions"], in_process(policy, obs)), name
        with connect(srv.url, compression=None) as ws:  # bytes no client library would send
            unpackb(ws.recv())
            for blob in (b"\xc1garbage\x00", msgpack.packb([1, 2, 3]), msgpack.packb({"prompt": 3})):
                ws.send(blob)
                assert ws.recv().startswith("error: ")
            ws.send("a text frame")
            assert "expected a binary msgpack message" in ws.recv()
            ws.send(packb(observation(rng, 3)))
            assert unpackb(ws.recv())["actions"].shape == (8, 7)
        stats = srv.server.stats()
    assert stats["refused"] == len(_bad_requests(rng)) + 4 and stats["items"] == len(_bad_requests(rng)) + 1


def test_an_oversized_frame_closes_only_that_connection_with_code_1009():
    policy = ZeroPolicy()
    rng = np.random.default_rng(6)
    with serve_in_thread(policy, max_message_bytes=64 * 1024) as srv:
        other = Client(srv.url)
        with connect(srv.url, compression=None, max_size=None) as ws:
            unpackb(ws.recv())
            ws.send(packb(observation(rng, 1, side=256)))  # ~390 kB > 64 kB
            with pytest.raises(ConnectionClosed) as info:
                ws.recv()
            assert info.value.rcvd is not None and info.value.rcvd.code == 1009
        assert other.infer(observation(rng, 2, side=32))["actions"].shape == (8, 7)


def test_a_client_that_leaves_before_its_batch_costs_nothing():
    """A queued request whose client goes away is dropped before the model sees it."""
    policy = tiny_policy("l1")
    rng = np.random.default_rng(7)
    # an idle second client keeps the batch open (it might still send) for up to 3 s
    with serve_in_thread(policy, max_wait_ms=3000) as srv:
        stay = Client(srv.url)
        with connect(srv.url, compression=None) as ws:
            unpackb(ws.recv())
            ws.send(packb(observation(rng, 1)))
        for _ in range(200):  # until the server has seen it go (bounded: 10 s)
            if srv.server.stats()["disconnected_waiting"]:
                break
            time.sleep(0.05)
        obs = observation(rng, 2)
        np.testing.assert_array_equal(stay.infer(obs)["actions"], in_process(policy, obs))
    stats = srv.server.stats()
    assert stats["disconnected_waiting"] == 1 and stats["cancelled_items_skipped"] == 1
    assert stats["items"] == 1 and stats["batches"] == 1  # only the client that stayed was computed


def test_a_client_that_leaves_mid_batch_leaves_the_server_serving():
    policy = tiny_policy("lie")
    rng = np.random.default_rng(8)
    with serve_in_thread(policy, max_wait_ms=0) as srv:
        for _ in range(3):
            with connect(srv.url, compression=None) as ws:
                unpackb(ws.recv())
                ws.send(packb(observation(rng, 1)))
        obs = observation(rng, 2)
        np.testing.assert_array_equal(Client(srv.url).infer(obs)["actions"], in_process(policy, obs))
        stats = srv.server.stats()
    assert stats["disconnected_waiting"] + stats["replies_dropped"] + stats["cancelled_items_skipped"] >= 3


def test_a_token_is_required_when_set_and_the_default_bind_is_loopback():
    with serve_in_thread(ZeroPolicy(), token="s3cret") as srv:
        assert srv.server.config.host == "127.0.0.1"
        for key in (None, "wrong"):
            with pytest.raises(InvalidStatus, match="401"):
                Client(srv.url, api_key=key)
        client = Client(srv.url, api_key="s3cret")
        assert client.get_server_metadata()["auth"].startswith("header 'Authorization: Api-Key")
        assert client.infer(observation(np.random.default_rng(9), 1, side=16))["actions"].shape == (8, 7)
        assert srv.server.stats()["auth_rejected"] == 2


def test_sixteen_clients_lose_no_request_and_share_batches():
    """Load test: 16 openpi clients on loopback, a fixed number of requests each (the loops end by themselves).

    The max wait is far longer than any round trip, so a batch closes only when it is full, i.e. when all
    16 connections are waiting: the batches are then exactly one per round of requests whatever the
    machine's load (a short max wait would make their sizes depend on timing)."""
    policy = tiny_policy("l1")
    n_clients, n_requests = 16, 6
    requests = {(c, r): observation(np.random.default_rng(1000 * c + r), seed=100 * c + r) for c in range(n_clients)
                for r in range(n_requests)}
    replies: dict[tuple[int, int], dict] = {}
    errors: list[BaseException] = []
    with serve_in_thread(policy, max_batch=16, max_wait_ms=120_000, batching="batched") as srv:
        clients = [Client(srv.url) for _ in range(n_clients)]
        start = threading.Barrier(n_clients)

        def run(c: int) -> None:
            try:
                start.wait(timeout=60)
                for r in range(n_requests):
                    replies[(c, r)] = clients[c].infer(requests[(c, r)])
            except BaseException as err:  # surfaced below
                errors.append(err)

        threads = [threading.Thread(target=run, args=(c,)) for c in range(n_clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=300)
    stats = srv.server.stats()  # after the server stopped: every counter final
    assert not errors and not any(t.is_alive() for t in threads)
    assert sorted(replies) == sorted(requests)  # none lost
    assert stats["items"] == stats["replies"] == n_clients * n_requests
    assert stats["batches"] == n_requests and stats["closed_full"] == n_requests  # every round one model call
    assert all(r["server_timing"]["batch_size"] == n_clients for r in replies.values())
    for key, obs in requests.items():  # each with its own seed: as if it had been alone
        assert replies[key]["noise_seed"] == obs["noise_seed"]
        np.testing.assert_allclose(replies[key]["actions"], in_process(policy, obs), atol=1e-5)
