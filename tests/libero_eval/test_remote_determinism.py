"""'Same seed and inputs -> same chunk' holds bit for bit by default (one model call per observation, as the
harness's per_sample), and the metadata of a batched server states the tolerance instead of promising it."""

from __future__ import annotations

import numpy as np
import pytest
from websockets.sync.client import connect

from libero_eval.remote.codec import packb, unpackb
from tests.libero_eval.serving_helpers import in_process, observation, serve_in_thread, tiny_policy


def _batched_request(obs: list[dict]) -> dict:
    msg = {k: np.stack([o[k] for o in obs]) for k in ("observation/image", "observation/wrist_image",
                                                        "observation/state")}
    msg.update(prompt=[o["prompt"] for o in obs], noise_seed=[o["noise_seed"] for o in obs])
    return msg


def _ask(url: str, msg: dict) -> tuple[dict, dict]:
    ws = connect(url, compression=None, max_size=None)
    meta = unpackb(ws.recv())
    ws.send(packb(msg))
    reply = unpackb(ws.recv(timeout=120))
    ws.close()
    return meta, reply


@pytest.mark.parametrize("head", ["l1", "lie"])
def test_sixteen_observations_together_give_the_chunks_each_gives_alone(head):
    policy = tiny_policy(head)
    rng = np.random.default_rng(5)
    obs = [observation(rng, 100 + i, side=32) for i in range(16)]
    with serve_in_thread(policy) as srv:
        meta, reply = _ask(srv.url, _batched_request(obs))
    assert meta["limits"]["batching"] == "per_sample" and "bit-identical" in meta["determinism"]
    assert reply["server_timing"]["batch_size"] == 16  # gathered together, computed one by one
    for i, o in enumerate(obs):
        np.testing.assert_array_equal(reply["actions"][i], in_process(policy, o))


def test_a_batched_server_states_its_tolerance():
    with serve_in_thread(tiny_policy("l1"), batching="batched") as srv:
        meta, _ = _ask(srv.url, _batched_request([observation(np.random.default_rng(0), 1, side=32)]))
    assert meta["limits"]["batching"] == "batched"
    assert "up to float rounding that depends on the batch" in meta["determinism"]
    assert "--batching per_sample" in meta["determinism"]


def test_an_unknown_batching_is_refused():
    from libero_eval.remote.server import ServerConfig

    with pytest.raises(ValueError, match=r"batching 'sometimes': expected one of \('per_sample', 'batched'\)"):
        ServerConfig(batching="sometimes")
