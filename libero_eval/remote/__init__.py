"""Policies over the network: a websocket server (openpi's protocol, batched) and the harness's client.

``server`` serves any harness policy; ``client.RemotePolicy`` is what ``--policy ws://host:port``
loads. Imported only when used (needs ``websockets`` and ``msgpack``, the ``serve`` extra).
"""

TOKEN_ENV = "VLA_POLICY_TOKEN"  # the server's token, read by vla-serve and by the harness's client
SERVER_BATCHING = ("per_sample", "batched")  # one model call per observation (bit-identical chunks), or one per batch
