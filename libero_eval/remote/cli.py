"""``vla-serve`` / ``scripts/serve_policy.py``: serve one harness policy over openpi's websocket protocol.

  vla-serve runs/lie-seed0/policy --port 8000                      # loopback only
  VLA_POLICY_TOKEN=secret vla-serve runs/lie-seed0/policy --host 0.0.0.0 --device cuda
  vla-serve zero --port 0                                          # a baseline, any free port

The policy is whatever the evaluation harness resolves (``libero_eval.policies.load_policy``): a
policy directory, a baseline (``random``, ``zero``) or any other spec it learns.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys
from pathlib import Path
from typing import Any

from typing import TYPE_CHECKING

from . import SERVER_BATCHING, TOKEN_ENV

if TYPE_CHECKING:  # imported when used: --help needs none of them (they bring torch and websockets)
    from ..policies import LoadedPolicy
    from .server import PolicyServer

# policies the wire protocol cannot serve: what they need is not in an observation
NOT_SERVABLE = {"scripted": "it reads the simulator's privileged state (object poses), which an openpi observation "
                            "does not carry; evaluate it in-process: vla-eval --policy scripted"}

log = logging.getLogger("vla-serve")

GRIPPER_DOCS = {
    "libero": "continuous, LIBERO's sign: > 0 close, <= 0 open (-1 open, +1 close); binarize with sign",
    "oft": "OFT's released convention: [0, 1] with 1 = open; map with -(2 g - 1), then binarize",
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="vla-serve", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("policy", help="policy directory or baseline (random, zero), as eval_libero.py --policy")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default loopback; 0.0.0.0 for all)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (0: any free port, printed on start)")
    p.add_argument("--device", default="cpu", help="torch device of the policy (default: cpu)")
    p.add_argument("--torch-threads", type=int, help="the model's intra-op CPU threads (default: the CPUs this "
                   "process may use minus one, at least 1: one is left to the event loop that reads requests)")
    p.add_argument("--max-batch", type=int, default=16, help="most observations gathered at once (default: 16)")
    p.add_argument("--max-wait-ms", type=float, default=10.0,
                   help="longest a request waits for others to join (default: 10)")
    p.add_argument("--batching", choices=SERVER_BATCHING, default="per_sample",
                   help="per_sample (default): one model call per observation, chunks bit-identical to a request "
                        "sent alone, as the harness's per_sample; batched: one call for the gathered observations "
                        "(faster on a GPU; chunks differ by float rounding, ~1e-7)")
    p.add_argument("--max-message-mb", type=float, default=32.0,
                   help="larger frames are refused (close code 1009; default: 32)")
    p.add_argument("--token-file", help=f"require this file's token (default: ${TOKEN_ENV} if set, else no token)")
    p.add_argument("--seed", type=int, default=0,
                   help="for noise seeds the server draws when a request has none (default: 0)")
    p.add_argument("--name", help="policy id announced in the metadata (default: as the harness names it)")
    p.add_argument("--group")
    p.add_argument("--training-seed", type=int)
    p.add_argument("-v", "--verbose", action="store_true")
    return p.parse_args(argv)


def _token(a: argparse.Namespace) -> str | None:
    if a.token_file:
        token = Path(a.token_file).read_text().strip()
        if not token:
            raise ValueError(f"--token-file {a.token_file}: empty")
        return token
    return os.environ.get(TOKEN_ENV) or None


def labels_of(lp: "LoadedPolicy") -> dict[str, Any]:
    """What the metadata says about the policy (and what remote harness records are labelled with)."""
    config = getattr(lp.policy, "config", None)
    convention = getattr(lp, "gripper_convention", None) or "libero"
    return {"policy_id": lp.policy_id, "group": lp.group, "training_seed": lp.training_seed, "source": lp.source,
            "fingerprint": lp.fingerprint, "head": getattr(config, "head_name", None), "gripper_convention": convention,
            "gripper_doc": GRIPPER_DOCS.get(convention, convention)}


def build_server(lp: "LoadedPolicy", config: Any) -> "PolicyServer":
    from ..protocol import OPEN_LOOP_STEPS
    from .server import PolicyServer

    config_obj = getattr(lp.policy, "config", None)
    chunk = int(getattr(config_obj, "chunk_size", OPEN_LOOP_STEPS))
    return PolicyServer(lp.policy, labels_of(lp), config, chunk_size=chunk)


class _Stop:
    """SIGTERM/SIGINT while the policy loads (before the event loop installs its own handlers, which
    asyncio removes again when the loop closes): remembered, and then nothing is served; any later
    signal outside the loop goes to ``request_stop`` (harmless once ``serve`` has returned)."""

    def __init__(self) -> None:
        self.requested, self.server = False, None

    def __call__(self, signum: int, frame: Any = None) -> None:
        self.requested = True
        log.info("received %s", signal.Signals(signum).name)
        if self.server is not None:
            self.server.request_stop()


def _torch_threads(requested: int | None) -> int | None:
    """Set the model's CPU threads deliberately (torch's default takes every core, then its threads and the
    event loop fight over them); None when torch is not loaded (the baselines need none)."""
    if "torch" not in sys.modules:
        return None
    import torch

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = requested if requested is not None else max(1, cpus - 1)
    if n < 1:
        raise ValueError(f"--torch-threads: expected >= 1, got {n}")
    torch.set_num_threads(n)
    return n


def keep_freed_memory() -> bool:
    """glibc: keep freed memory in the process instead of handing it back to the kernel at every free.

    By default glibc returns the top of a heap to the kernel once more than 128 KiB of it are free, and
    serves allocations above an adaptive threshold with fresh mmaps. A server that frees a batch's
    activations and a stream of 400 KB messages every few ms then faults every page back in on the next
    batch: measured with the l1 tiny policy and 16 LIBERO-sized clients, 100 to 240 page faults per
    chunk in the model thread (0.3 to 0.4 ms of system CPU per chunk, 5 to 6 ms per batch of 16), none
    with these settings. The price is that the process keeps its peak heap. Elsewhere (no glibc) this
    does nothing."""
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
    return bool(mallopt(m_mmap_threshold, 32 * 2**20)) and bool(mallopt(m_trim_threshold, 512 * 2**20))


async def _run(server: "PolicyServer") -> None:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):  # the loop's handlers wake its selector from any thread
        loop.add_signal_handler(sig, server.request_stop)
    await server.serve(ready=lambda port: print(f"vla-serve: ready on ws://{server.config.host}:{port}",
                                                file=sys.stderr, flush=True))


def main(argv: list[str] | None = None) -> int:
    stop = _Stop()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _main(parse_args(argv), stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _main(a: argparse.Namespace, stop: _Stop) -> int:
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    if a.policy in NOT_SERVABLE:
        print(f"error: vla-serve {a.policy}: not servable: {NOT_SERVABLE[a.policy]}", file=sys.stderr)
        return 2
    from ..policies import load_policy
    from .server import ServerConfig

    try:
        config = ServerConfig(host=a.host, port=a.port, max_batch=a.max_batch, max_wait_ms=a.max_wait_ms, batching=a.batching,
                              max_message_bytes=int(a.max_message_mb * 2**20), token=_token(a), seed=a.seed)
        if sys.platform.startswith("linux") and keep_freed_memory():
            log.info("malloc: freed memory is kept for reuse (mmap threshold 32 MiB, trim threshold 512 MiB)")
        log.info("loading the policy %s (SIGTERM now: exit without serving)", a.policy)
        lp = load_policy(a.policy, a.device, a.name, a.group, a.training_seed)
        threads = _torch_threads(a.torch_threads)
    except (ValueError, KeyError, FileNotFoundError, TypeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if config.host not in ("127.0.0.1", "localhost", "::1") and config.token is None:
        log.warning("serving on %s without a token: anyone who reaches this port can use the policy", config.host)
    if threads is not None:
        log.info("torch intra-op threads: %d", threads)
    server = build_server(lp, config)
    stop.server = server
    if stop.requested:  # stopped while the policy was loading: nothing was received, nothing to finish
        log.info("stopped before serving")
        return 0
    try:
        asyncio.run(_run(server))
    except OSError as err:  # the port is taken (EADDRINUSE), the host is not this machine's, ...
        print(f"error: cannot listen on {config.host}:{config.port}: {err.strerror or err} (another server on this "
              "port? --port 0 picks a free one)", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
