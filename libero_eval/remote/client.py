"""A remote policy for the harness: ``predict_action_chunk`` over the websocket protocol.

The runner's batch (one observation per waiting simulator worker) travels as one batched request,
so the server can merge it with other machines' requests. A dropped connection (closed, refused,
timed out) is reconnected and the same request sent again (same seeds, so the same answer); after
``retries`` failed attempts the call raises ``ConnectionError`` and the runner records the episodes
in flight as crashes, never as failures. A refusal from the server (``error: ...``) is not retried:
it would be refused again.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

import numpy as np
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import ClientConnection, connect

from . import TOKEN_ENV
from .codec import DecodeError, packb, unpackb
from .schema import ACTIONS_KEY, IMAGE_KEY, PROMPT_KEY, SEED_KEY, STATE_KEY, WRIST_KEY

log = logging.getLogger(__name__)


class ServerRefused(RuntimeError):
    """The server answered with an error text (a bad request or a policy error)."""


class RemotePolicy:
    def __init__(self, url: str, token: str | None = None, retries: int = 3, retry_wait_s: float = 2.0,
                 timeout_s: float = 300.0):
        self.url, self.token, self.retries = url, token, retries
        self.retry_wait_s, self.timeout_s = retry_wait_s, timeout_s
        self.reconnects = 0
        self._ws: ClientConnection | None = None
        self.metadata: dict[str, Any] = {}
        self._connect()

    def _connect(self) -> None:
        headers = {"Authorization": f"Api-Key {self.token}"} if self.token else None
        try:
            ws = connect(self.url, compression=None, max_size=None, additional_headers=headers,
                         open_timeout=min(30.0, self.timeout_s))
        except InvalidURI as err:
            raise ValueError(f"--policy {self.url}: not a websocket address ({err})") from None
        try:
            meta = unpackb(ws.recv(timeout=self.timeout_s))
        except BaseException:
            ws.close()
            raise
        if not isinstance(meta, dict) or "policy" not in meta:
            ws.close()
            raise ConnectionError(f"{self.url}: the server's first message is not a vla-lie-head policy metadata map")
        self._ws, self.metadata = ws, meta

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None

    def _exchange(self, data: bytes) -> Any:
        if self._ws is None:
            self._connect()
        self._ws.send(data)
        reply = self._ws.recv(timeout=self.timeout_s)
        if isinstance(reply, str):
            raise ServerRefused(f"policy server {self.url}: {reply}")
        return unpackb(reply)

    def predict_action_chunk(self, batch: dict[str, Any]) -> np.ndarray:
        """The harness batch (``images`` uint8 (B, 2, H, W, 3) upright, ``proprio`` (B, 8), ...) -> (B, H, 7)."""
        images = np.asarray(batch["images"])
        n = len(batch["instruction"])
        msg = {IMAGE_KEY: np.ascontiguousarray(images[:, 0]), WRIST_KEY: np.ascontiguousarray(images[:, 1]),
               STATE_KEY: np.asarray(batch["proprio"], dtype=np.float32), PROMPT_KEY: list(batch["instruction"])}
        if batch.get("noise_seed") is not None:
            msg[SEED_KEY] = [int(s) for s in batch["noise_seed"]]
        data = packb(msg)
        last: BaseException | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                self.close()
                self.reconnects += 1
                time.sleep(self.retry_wait_s * attempt)
            try:
                reply = self._exchange(data)
                break
            except (ConnectionClosed, OSError, TimeoutError, InvalidHandshake, EOFError) as err:
                last = err
                log.warning("policy server %s: %s: %s (attempt %d of %d)", self.url, type(err).__name__, err,
                            attempt + 1, self.retries + 1)
        else:
            self.close()
            raise ConnectionError(f"policy server {self.url} unreachable after {self.retries + 1} attempts: "
                                  f"{type(last).__name__}: {last}")
        if not isinstance(reply, dict) or ACTIONS_KEY not in reply:
            raise DecodeError(f"policy server {self.url}: the reply has no {ACTIONS_KEY!r}")
        actions = np.asarray(reply[ACTIONS_KEY], dtype=np.float32)
        if actions.ndim != 3 or actions.shape[0] != n:
            raise DecodeError(f"policy server {self.url}: expected actions (B={n}, H, 7), got {actions.shape}")
        return actions




def connect_remote_policy(url: str) -> tuple[RemotePolicy, dict]:
    """``ws://host:port`` -> the connected policy and the server's labels (``policy_id``, ``group``,
    ``training_seed``), so its records pair with the same policy run in-process. The token, if any, comes from
    ``$VLA_POLICY_TOKEN``."""
    policy = RemotePolicy(url, token=os.environ.get(TOKEN_ENV) or None)
    return policy, policy.metadata.get("policy") or {}
