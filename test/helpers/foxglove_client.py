"""A minimal Foxglove WebSocket protocol client for the live-view tests (test/graph/test_live_view.py).

Connects with the SDK's subprotocol (``foxglove.sdk.v1``; ``foxglove.websocket.v1`` offered too),
reads the ``advertise`` messages, subscribes to the topics asked for and collects the binary
``MessageData`` frames (opcode 1: u32 subscription id, u64 log time, payload), little-endian.
"""
from __future__ import annotations

import json
import struct
import time

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def collect(url: str, topics, until, timeout: float = 30.0, subscribed=None):
    """Subscribe to ``topics``; return ``({topic: [(log_time_ns, payload_bytes)]}, {channel_id: channel})``
    once ``until(received)`` is true, the server closes, or ``timeout`` (a bound on the wait) passes.
    ``subscribed`` (a threading.Event) is set once a subscription to every topic has been sent."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    got = {t: [] for t in topics}
    chans, subs, next_id = {}, {}, 1
    deadline = time.monotonic() + timeout
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout, max_size=2**26) as ws:
        while time.monotonic() < deadline and not until(got):
            try:
                m = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                break
            if isinstance(m, str):
                j = json.loads(m)
                if j.get("op") == "advertise":
                    for c in j["channels"]:
                        chans[c["id"]] = c
                        if c["topic"] in got and c["id"] not in subs.values():
                            subs[next_id] = c["id"]
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": next_id, "channelId": c["id"]}]}))
                            next_id += 1
                    if subscribed is not None and {chans[c]["topic"] for c in subs.values()} >= set(got):
                        subscribed.set()
            elif m and m[0] == 1:
                sub, log_time = struct.unpack_from("<IQ", m, 1)
                got[chans[subs[sub]]["topic"]].append((log_time, bytes(m[13:])))
    return got, chans
