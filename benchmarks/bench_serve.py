#!/usr/bin/env python
"""Policy-server throughput and latency on loopback against in-process calls, in the same run; prints JSON.

A tiny real policy (random weights, the CPU config's 56 px backbone) is saved, served by
``scripts/serve_policy.py`` in its own process (with the torch threads of the in-process baseline), and
driven by 1, 4 and 16 concurrent clients, each an ``openpi_client.WebsocketClientPolicy`` when
installed, sending LIBERO-sized observations (two 256 px images). The clients live in
``--client-processes`` worker processes (threads within each), as robots are separate machines: 16
clients as threads of one Python process queue behind one GIL and measure the load generator, not
the server. In the same run and interleaved with them: in-process ``predict_action_chunk`` at batch 1
and at batch 16. Reported per head: throughput (chunks/s), p50/p99 latency, mean batch, the server's
throughput at 16 clients over in-process batch 16 (target >= 0.8), the batching gain (16 clients over
1), and the per-request overhead beyond the model call: client latency at one client minus the model
time the server measured for that request (target < 5 ms), and minus an in-process batch-1 call;
CPU-time ratios beside the wall-clock ones (the load of a shared machine distorts the latter), the
server's system CPU and minor page faults per chunk (and the in-process calls' faults), the
1-minute load average, and the server's own count of why each batch closed. Every number is the
median over ``--repeats`` rounds, after ``--warmup-rounds`` discarded ones; each round's ratios are listed too.

The floor: in the same rounds, as many clients drive a second server that serves the ``zero`` policy
(no model). Its time for one round of requests (one from every client) is what the websocket
transport, the codec, the batcher and the clients' own CPU cost on this machine. A server that
gathers, computes and replies in turn cannot have a shorter cycle than model call + floor, so
``ceiling_server_vs_in_process_batch`` (model / (model + floor)) is the best its headline ratio can
be here, and ``cycle_ms.server_beyond_model_and_floor_ms`` is the server's own waste per cycle. On 2
cores most of the floor is the clients' own CPU (``openpi_client`` packs and masks 400 KB a request
on the server's cores); robots on their own machines would not charge it to the server.

  python benchmarks/bench_serve.py --heads l1 lie --repeats 5 --out results/bench/serve.json
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from libero_eval.remote.codec import packb, unpackb  # noqa: E402  (torch: only where the policy is built)

ROOT = Path(__file__).resolve().parents[1]
PROMPTS = ("put the bowl on the plate", "open the drawer", "turn on the stove")


def _stats():
    from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics

    rng = np.random.default_rng(0)
    act = rng.uniform(-1, 1, (200, 7)) * np.array([0.8, 0.8, 0.8, 0.6, 0.6, 0.6, 1.0])
    return DatasetStatistics(action=DimensionStatistics.from_samples(act, mask=np.array([True] * 6 + [False])),
                             proprio=DimensionStatistics.from_samples(rng.normal(size=(200, 8))),
                             num_transitions=200, num_trajectories=4, name="bench")


def observation(rng: np.random.Generator, seed: int, side: int) -> dict:
    return {"observation/image": rng.integers(0, 256, (side, side, 3), dtype=np.uint8),
            "observation/wrist_image": rng.integers(0, 256, (side, side, 3), dtype=np.uint8),
            "observation/state": rng.normal(size=8).astype(np.float32),
            "prompt": PROMPTS[seed % len(PROMPTS)], "noise_seed": seed}


class ServerProcess:
    """``scripts/serve_policy.py`` in its own process; ``url`` read from its ready line, its final counters
    (batches, items, why each batch closed) from its ``stopped:`` line."""

    def __init__(self, *args: str):
        cmd = [sys.executable, str(ROOT / "scripts" / "serve_policy.py"), *args, "--port", "0"]
        # its own process group (for killpg) but this session: a new session would also be a new scheduler
        # autogroup (Linux), with its own CPU share and niceness, and the in-process baseline measured here
        # would not compete on equal terms (seen: 8x apart on a loaded machine)
        self.proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                                     env={**os.environ, "PYTHONPATH": str(ROOT)}, preexec_fn=os.setpgrp)
        for line in self.proc.stderr:
            found = re.search(r"ready on (ws://\S+)", line)
            if found:
                self.url = found.group(1)
                break
        else:
            raise RuntimeError(f"the server exited with code {self.proc.wait()} before it was ready")
        self.final: dict = {}
        self._drain = threading.Thread(target=self._read, daemon=True)
        self._drain.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            found = re.search(r"stopped: (\{.*\})", line)
            if found:
                self.final = ast.literal_eval(found.group(1))

    def stop(self) -> dict:
        os.killpg(self.proc.pid, signal.SIGTERM)
        self.proc.wait(60)
        self._drain.join(10)
        return self.final


class _ProjectClient:
    """The same protocol through the project's codec (when openpi_client is not installed)."""

    def __init__(self, url: str):
        from websockets.sync.client import connect

        self._ws = connect(url, compression=None, max_size=None)
        unpackb(self._ws.recv())

    def infer(self, obs: dict) -> dict:
        self._ws.send(packb(obs))
        return unpackb(self._ws.recv())

    def close(self) -> None:
        self._ws.close()


def _close(client) -> None:
    """Idle open connections make the server wait for them (up to max-wait): close each round's clients.
    ``WebsocketClientPolicy`` has no close method; its connection is its ``_ws``."""
    (getattr(client, "close", None) or client._ws.close)()


def _client_class():
    try:
        from openpi_client.websocket_client_policy import WebsocketClientPolicy

        return WebsocketClientPolicy, "openpi_client"
    except ImportError:
        return _ProjectClient, "libero_eval.remote.codec"


def _as_batch(obs: list[dict]) -> dict:
    return {"images": np.stack([np.stack([o["observation/image"], o["observation/wrist_image"]]) for o in obs]),
            "proprio": np.stack([o["observation/state"] for o in obs]),
            "instruction": [o["prompt"] for o in obs], "noise_seed": [o["noise_seed"] for o in obs]}


def _autogroup() -> str | None:
    """The scheduler group this run shares the CPU in (Linux autogroup: per session, with its own nice)."""
    try:
        return Path("/proc/self/autogroup").read_text().strip()
    except OSError:
        return None


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc); immune to how loaded the machine is."""
    return sum(_proc_stat(pid)[:2])


def _proc_stat(pid: int) -> tuple[float, float, int]:
    """User CPU s, system CPU s and minor page faults of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick, int(fields[7])


def in_process(policy, obs: list[dict], batch: int, calls: int) -> dict:
    b = _as_batch(obs[:batch])
    policy.predict_action_chunk(b)
    times = []
    cpu0, faults0 = time.process_time(), _proc_stat(os.getpid())[2]
    for _ in range(calls):
        t0 = time.perf_counter()
        policy.predict_action_chunk(b)
        times.append(time.perf_counter() - t0)
    cpu = (time.process_time() - cpu0) / (calls * batch)
    faults = (_proc_stat(os.getpid())[2] - faults0) / (calls * batch)
    ms = 1000 * float(np.median(times))
    return {"batch": batch, "ms_per_call": ms, "chunks_per_s": batch * 1000 / ms, "cpu_ms_per_chunk": 1000 * cpu,
            "page_faults_per_chunk": faults}


def _client_loop(conn, obs: list[dict], first: int, requests: int, out: dict) -> None:
    t0 = time.monotonic()
    for r in range(requests):
        t = time.monotonic()
        reply = conn.infer(obs[(first + r) % len(obs)])
        out["lat"].append(time.monotonic() - t)
        out["infer"].append(reply["server_timing"]["infer_ms"])
        out["sizes"].append(int(reply["server_timing"]["batch_size"]))
    out["start"], out["end"] = t0, time.monotonic()


def worker(url: str, image_size: int) -> None:
    """A client process: per command line ``{"clients": [ids], "requests": R}`` it opens and warms one
    connection per id, says ``ready``, waits for ``go``, runs them (threads), prints what it measured.
    ``time.monotonic`` is one clock for all processes of the machine, so the parent can span them."""
    client_cls, _ = _client_class()
    rng = np.random.default_rng(0)
    obs = [observation(rng, seed=i, side=image_size) for i in range(64)]
    while line := sys.stdin.readline():
        cmd = json.loads(line)
        conns = [client_cls(url) for _ in cmd["clients"]]
        for c in conns:
            c.infer(obs[0])  # warm
        print("ready", flush=True)
        sys.stdin.readline()
        outs = [{"lat": [], "infer": [], "sizes": []} for _ in conns]
        cpu0 = time.process_time()
        threads = [threading.Thread(target=_client_loop, args=(c, obs, i * cmd["requests"], cmd["requests"], o))
                   for c, i, o in zip(conns, cmd["clients"], outs)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        cpu = time.process_time() - cpu0
        for c in conns:
            _close(c)
        merged = {k: [x for o in outs for x in o[k]] for k in ("lat", "infer", "sizes")}
        print(json.dumps({**merged, "start": min(o["start"] for o in outs), "end": max(o["end"] for o in outs),
                          "cpu_s": cpu}), flush=True)


class ClientWorkers:
    """``n`` worker processes (this script with ``--worker``), reused by every round of one head."""

    def __init__(self, url: str, n: int, image_size: int):
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", url, "--image-size", str(image_size)]
        self.procs = [subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                       env={**os.environ, "PYTHONPATH": str(ROOT)}) for _ in range(n)]

    def _ask(self, proc: subprocess.Popen, text: str) -> None:
        proc.stdin.write(text + "\n")
        proc.stdin.flush()

    def _line(self, proc: subprocess.Popen) -> str:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"a client worker exited with code {proc.wait()}")
        return line

    def run(self, clients: int, requests: int, server_pid: int) -> dict:
        groups = [(p, list(range(w, clients, len(self.procs)))) for w, p in enumerate(self.procs)]
        groups = [(p, ids) for p, ids in groups if ids]
        for p, ids in groups:
            self._ask(p, json.dumps({"clients": ids, "requests": requests}))
        for p, _ in groups:
            assert self._line(p).strip() == "ready"
        before = _proc_stat(server_pid)
        for p, _ in groups:
            self._ask(p, "go")
        outs = [json.loads(self._line(p)) for p, _ in groups]
        after = _proc_stat(server_pid)
        cpu_server = after[0] + after[1] - before[0] - before[1]
        wall = max(o["end"] for o in outs) - min(o["start"] for o in outs)
        all_ms = 1000 * np.asarray([x for o in outs for x in o["lat"]])
        extra = all_ms - np.asarray([x for o in outs for x in o["infer"]])
        n = clients * requests
        return {"clients": clients, "requests": n, "client_processes": len(groups), "chunks_per_s": n / wall,
                "p50_ms": float(np.percentile(all_ms, 50)), "p99_ms": float(np.percentile(all_ms, 99)),
                "mean_batch": float(np.mean([x for o in outs for x in o["sizes"]])),
                "beyond_model_p50_ms": float(np.percentile(extra, 50)),
                "server_cpu_ms_per_chunk": 1000 * cpu_server / n,
                "server_sys_cpu_ms_per_chunk": 1000 * (after[1] - before[1]) / n,
                "server_page_faults_per_chunk": (after[2] - before[2]) / n,
                "client_cpu_ms_per_chunk": 1000 * sum(o["cpu_s"] for o in outs) / n}

    def close(self) -> None:
        for p in self.procs:
            p.stdin.close()
        for p in self.procs:
            p.wait(60)


def bench_head(head: str, a: argparse.Namespace) -> dict:
    import torch

    from vla_lie_head.backbone import BackboneConfig
    from vla_lie_head.policy import PolicyConfig, VLAPolicy

    torch.manual_seed(0)
    cfg = PolicyConfig(backbone=BackboneConfig(name="tiny", image_size=56, seed=0), head={"name": head})
    policy = VLAPolicy(cfg, _stats())
    rng = np.random.default_rng(0)
    obs = [observation(rng, seed=i, side=a.image_size) for i in range(64)]
    rounds, warm = [], []
    with tempfile.TemporaryDirectory() as tmp:
        policy.save_pretrained(Path(tmp) / "policy")
        server = ServerProcess(str(Path(tmp) / "policy"), "--max-batch", str(a.max_batch),
                               "--max-wait-ms", str(a.max_wait_ms), "--torch-threads", str(torch.get_num_threads()),
                               "--batching", a.batching)
        # the same server with the ``zero`` policy (no model) and its own clients: what one round of requests
        # from every client costs on this machine when the model costs nothing (transport, codec, batcher and
        # the clients' own CPU on the same cores), so the headline ratio can be read against its ceiling
        floor_server = ServerProcess("zero", "--max-batch", str(a.max_batch), "--max-wait-ms", str(a.max_wait_ms),
                                     "--batching", a.batching)
        load_before = os.getloadavg()
        procs = min(a.client_processes, max(a.clients))
        workers = ClientWorkers(server.url, procs, a.image_size)
        floor_workers = ClientWorkers(floor_server.url, procs, a.image_size)
        try:
            for k in range(a.warmup_rounds + a.repeats):
                r = {"in_process": {b: in_process(policy, obs, b, a.calls) for b in (1, a.max_batch)},
                     "server": {n: workers.run(n, a.requests, server.proc.pid) for n in a.clients},
                     "floor": floor_workers.run(max(a.clients), a.requests, floor_server.proc.pid)}
                again = in_process(policy, obs, a.max_batch, a.calls)  # the load drifts: bracket the server runs
                hi = r["in_process"][a.max_batch]
                hi["ms_per_call"] = (hi["ms_per_call"] + again["ms_per_call"]) / 2
                hi["chunks_per_s"] = a.max_batch * 1000 / hi["ms_per_call"]
                hi["cpu_ms_per_chunk"] = (hi["cpu_ms_per_chunk"] + again["cpu_ms_per_chunk"]) / 2
                (rounds if k >= a.warmup_rounds else warm).append(r)
        finally:
            workers.close()
            floor_workers.close()
            counters = server.stop()
            floor_server.stop()
    out = summarize(rounds, a)
    if warm:  # shown, not counted
        out["warmup_per_round"] = summarize(warm, a)["per_round"]
    out["server_counters"] = counters  # over all rounds, warm-up requests included
    out["load_average_1min"] = {"before": load_before[0], "after": os.getloadavg()[0]}
    return out


_SIDES = ("in_process_batch_ms_per_call", "server_chunks_per_s", "server_mean_batch")  # per round, not ratios
_CYCLES = ("server_cycle_ms", "floor_cycle_ms", "server_beyond_model_and_floor_ms")  # per round, in ms


def _cycle(r: dict, hi: int, n_hi: int) -> dict:
    """One round of requests from every client: the server's cycle, the floor's (no model), what is left of the
    server's beyond the model call and the floor (its own waste), and the best ratio that a server which
    gathers, computes and replies in turn can reach here (model / (model + floor))."""
    model = r["in_process"][hi]["ms_per_call"] * n_hi / hi
    server = 1000 * n_hi / r["server"][n_hi]["chunks_per_s"]
    floor = 1000 * n_hi / r["floor"]["chunks_per_s"]
    return {"server_cycle_ms": server, "floor_cycle_ms": floor, "server_beyond_model_and_floor_ms": server - model - floor,
            "ceiling_server_vs_in_process_batch": model / (model + floor)}


def summarize(rounds: list[dict], a: argparse.Namespace) -> dict:
    hi, n_hi, n_lo = a.max_batch, max(a.clients), min(a.clients)
    per_round = [{
        "server_vs_in_process_batch": r["server"][n_hi]["chunks_per_s"] / r["in_process"][hi]["chunks_per_s"],
        "batching_gain_server": r["server"][n_hi]["chunks_per_s"] / r["server"][n_lo]["chunks_per_s"],
        "batching_gain_in_process": r["in_process"][hi]["chunks_per_s"] / r["in_process"][1]["chunks_per_s"],
        "overhead_beyond_model_ms": r["server"][n_lo]["beyond_model_p50_ms"],
        "overhead_vs_in_process_ms": r["server"][n_lo]["p50_ms"] - r["in_process"][1]["ms_per_call"],
        # CPU time, which the machine's load does not distort: the model's share of the server's CPU
        "in_process_cpu_over_server_cpu": r["in_process"][hi]["cpu_ms_per_chunk"] / r["server"][n_hi]["server_cpu_ms_per_chunk"],
        "cpu_overhead_ms_per_request": r["server"][n_lo]["server_cpu_ms_per_chunk"] + r["server"][n_lo]["client_cpu_ms_per_chunk"]
        - r["in_process"][1]["cpu_ms_per_chunk"],
        # the two sides of the headline ratio, so that a round's spread shows which side moved
        "in_process_batch_ms_per_call": r["in_process"][hi]["ms_per_call"],
        "server_chunks_per_s": r["server"][n_hi]["chunks_per_s"],
        "server_mean_batch": r["server"][n_hi]["mean_batch"],
        **_cycle(r, hi, n_hi),
    } for r in rounds]

    def med(f):
        return float(np.median([f(r) for r in rounds]))

    r0 = rounds[0]

    return {
        "in_process": {str(b): {k: med(lambda r, b=b, k=k: r["in_process"][b][k]) for k in r0["in_process"][b]}
                       for b in (1, hi)},
        "server": {str(n): {k: med(lambda r, n=n, k=k: r["server"][n][k]) for k in r0["server"][n]} for n in a.clients},
        "floor_zero_policy": {k: med(lambda r, k=k: r["floor"][k]) for k in r0["floor"]},
        "ratios": {k: float(np.median([p[k] for p in per_round])) for k in per_round[0] if k not in _SIDES + _CYCLES},
        "cycle_ms": {k: float(np.median([p[k] for p in per_round])) for k in _CYCLES},
        "per_round": per_round,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--heads", nargs="+", default=["l1", "lie"])
    p.add_argument("--clients", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--requests", type=int, default=8, help="requests per client per round")
    p.add_argument("--calls", type=int, default=8, help="in-process calls per batch size per round")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warmup-rounds", type=int, default=1,
                   help="whole rounds run first and discarded: during the first, the client processes are still "
                        "starting and slow the in-process baseline (measured: its batch-16 call 2-3x slower, so the "
                        "first round's ratio came out above 1 and pulled the median up)")
    p.add_argument("--image-size", type=int, default=256, help="camera side the clients send (LIBERO: 256)")
    p.add_argument("--max-batch", type=int, default=16)
    p.add_argument("--max-wait-ms", type=float, default=10.0, help="the server's default")
    p.add_argument("--batching", choices=["batched", "per_sample"], default="batched",
                   help="the server's --batching (default batched, as the committed run; per_sample: one model call "
                        "per observation, bit-identical chunks: what that costs)")
    p.add_argument("--client-processes", type=int, default=4, help="worker processes the clients are spread over")
    p.add_argument("--out", type=Path, help="also write the JSON here (e.g. results/bench/serve.json)")
    p.add_argument("--worker", metavar="URL", help=argparse.SUPPRESS)  # internal: run as a client process
    a = p.parse_args()
    if a.worker:
        return worker(a.worker, a.image_size)
    import torch

    torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))
    # the in-process baseline gets the server's allocator settings too, so the ratio compares the serving
    # path, not glibc's defaults (without them the in-process l1 calls take ~28 page faults per chunk)
    from libero_eval.remote.cli import keep_freed_memory

    malloc_kept = sys.platform.startswith("linux") and keep_freed_memory()
    _, client_name = _client_class()
    out = {"bench": "serve", "client": client_name, "client_processes": a.client_processes, "autogroup": _autogroup(),
           "torch_threads": torch.get_num_threads(), "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
           "cpu_count": os.cpu_count(), "image_size": a.image_size, "max_batch": a.max_batch,
           "max_wait_ms": a.max_wait_ms, "batching": a.batching, "repeats": a.repeats,
           "warmup_rounds": a.warmup_rounds, "targets": {
               "server_vs_in_process_batch": ">= 0.8", "overhead_beyond_model_ms": "< 5"},
           "in_process_malloc_kept": malloc_kept, "load_average_1min_at_start": os.getloadavg()[0],
           "heads": {h: bench_head(h, a) for h in a.heads}}
    text = json.dumps(out, indent=2)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
