"""The server as a process (``scripts/serve_policy.py``) and the harness's client (``--policy ws://``)."""

from __future__ import annotations

import asyncio
import platform
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from libero_eval.policies import ZeroPolicy, load_policy
from libero_eval.remote import cli
from libero_eval.remote.client import RemotePolicy, ServerRefused
from libero_eval.remote.codec import packb, unpackb
from tests.libero_eval.serving_helpers import ROOT, ServerProcess, observation, serve_in_thread, tiny_policy


def _harness_batch(rng, n: int, side: int = 64) -> dict:
    return {"images": rng.integers(0, 256, (n, 2, side, side, 3), dtype=np.uint8),
            "proprio": rng.normal(size=(n, 8)).astype(np.float32),
            "instruction": ["open the drawer"] * n, "noise_seed": list(range(50, 50 + n))}


def test_sigterm_finishes_the_batch_in_flight_then_exits(tmp_path):
    policy = tiny_policy("lie")
    policy.save_pretrained(tmp_path / "policy", metadata={"training_seed": 3})
    server = ServerProcess(str(tmp_path / "policy"), "-v", "--max-batch", "64")
    try:
        idle = connect(server.url, compression=None)
        unpackb(idle.recv())
        remote = RemotePolicy(server.url, retries=0)
        assert remote.metadata["policy"]["training_seed"] == 3 and remote.metadata["policy"]["head"] == "lie"
        batch = _harness_batch(np.random.default_rng(0), 16)
        result: dict = {}
        caller = threading.Thread(target=lambda: result.update(chunks=remote.predict_action_chunk(batch)))
        caller.start()
        server.wait_for("batch of 16 started", timeout=300)
        server.proc.send_signal(signal.SIGTERM)
        caller.join(timeout=300)
        try:
            code = server.proc.wait(timeout=300)
        except subprocess.TimeoutExpired:
            pytest.fail("the server did not exit after SIGTERM; its log:\n" + "".join(server.log)[-4000:])
        with pytest.raises(ConnectionClosed) as info:
            idle.recv(timeout=10)
        assert info.value.rcvd is not None and info.value.rcvd.code == 1001
    finally:
        server.stop(signal.SIGKILL)
    assert code == 0 and "stopped" in "".join(server.log)
    assert result["chunks"].shape == (16, 8, 7)  # the batch in flight was answered before the exit
    np.testing.assert_allclose(result["chunks"], policy.predict_action_chunk(batch), atol=1e-5)


def test_sigterm_while_the_policy_loads_exits_cleanly(tmp_path):
    """Before the event loop has installed its handlers, SIGTERM is remembered (not the default action,
    which kills with -15) and the script exits 0 without serving; if the loop was up by then, it stops
    as usual. Either way: exit code 0, a stop in the log, and no port ever served."""
    tiny_policy("l1").save_pretrained(tmp_path / "policy")
    cmd = [sys.executable, str(ROOT / "scripts" / "serve_policy.py"), str(tmp_path / "policy"), "--port", "0"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            env={"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PATH": ""})
    try:
        log = []
        for line in proc.stderr:
            log.append(line)
            if "loading the policy" in line:
                proc.send_signal(signal.SIGTERM)
                break
        log.extend(proc.stderr)
        code = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = "".join(log)
    assert code == 0, text[-3000:]
    assert "stopped before serving" in text or "stopped: " in text, text[-3000:]


def test_a_stop_requested_before_serve_starts_is_not_lost():
    """``request_stop`` that comes before ``serve`` has its loop (a signal right after start-up) is
    remembered: ``serve`` comes up, answers nothing and returns, rather than serving forever."""
    server = serve_in_thread(ZeroPolicy()).server
    server.request_stop()
    ports: list[int] = []
    asyncio.run(asyncio.wait_for(server.serve(ready=ports.append), 60))
    assert len(ports) == 1 and server.stopping and server.stats()["connections"] == 0


def test_the_serve_script_refuses_a_missing_policy_with_a_clear_error(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "serve_policy.py"), str(tmp_path / "nope")],
                          capture_output=True, text=True, timeout=120, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert done.returncode == 2 and "not a directory and not a baseline" in done.stderr


def test_the_harness_loads_ws_urls_with_the_server_labels_and_gets_equal_chunks():
    policy = tiny_policy("lie")
    rng = np.random.default_rng(1)
    with serve_in_thread(policy) as srv:
        lp = load_policy(srv.url)
        assert (lp.policy_id, lp.group, lp.training_seed, lp.source) == ("tiny", "lie", 7, srv.url)
        named = load_policy(srv.url, name="other", training_seed=1)
        assert (named.policy_id, named.training_seed) == ("other", 1)
        batch = _harness_batch(rng, 1)
        np.testing.assert_array_equal(lp.policy.predict_action_chunk(batch), policy.predict_action_chunk(batch))
        with pytest.raises(ServerRefused, match="expected shape"):
            lp.policy.predict_action_chunk({**batch, "proprio": np.zeros((1, 7), np.float32)})


def test_a_dropped_connection_is_retried_and_a_dead_server_raises_connection_error():
    rng = np.random.default_rng(2)
    first = serve_in_thread(ZeroPolicy())
    with first:
        port = first.server.port
        remote = RemotePolicy(first.url, retries=3, retry_wait_s=0.2)
        assert remote.predict_action_chunk(_harness_batch(rng, 2)).shape == (2, 8, 7)
    # the server went away and a new one came up on the same port: the call reconnects and succeeds
    with serve_in_thread(ZeroPolicy(), port=port):
        out = remote.predict_action_chunk(_harness_batch(rng, 3))
        assert out.shape == (3, 8, 7) and (out[..., -1] == -1).all() and remote.reconnects >= 1
    with pytest.raises(ConnectionError, match="unreachable after 4 attempts"):
        remote.predict_action_chunk(_harness_batch(rng, 1))


def test_a_harness_batch_shares_a_model_call_with_another_client():
    policy = tiny_policy("l1")
    rng = np.random.default_rng(3)
    with serve_in_thread(policy, max_wait_ms=2000) as srv:
        remote, other = RemotePolicy(srv.url), connect(srv.url, compression=None)
        unpackb(other.recv())
        other.send(packb(observation(rng, 9)))  # waits: the harness connection might still send
        out = remote.predict_action_chunk(_harness_batch(rng, 2))
        reply = unpackb(other.recv(timeout=30))
        other.close()
    assert out.shape == (2, 8, 7) and reply["server_timing"]["batch_size"] == 3


@pytest.mark.skipif(not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_the_server_process_keeps_freed_memory_under_glibc():
    """``vla-serve`` sets glibc's mmap and trim thresholds before loading the policy (page faults per chunk:
    150-170 without, 2-5 with, in bench_serve); mallopt returns 1 for each setting it accepts."""
    assert cli.keep_freed_memory() is True
