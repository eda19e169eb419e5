"""A Foxglove WebSocket client for benchmarks: subscribes to every advertised channel of a live
view (`hil bench --live`) and counts what arrives until the server closes.

    python benchmarks/live_client.py PORT [--timeout S]

Prints one JSON object: messages and bytes per topic, and the subprotocol.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import sys
import time

import websockets


async def listen(port: int, timeout_s: float) -> dict:
    t_end = time.monotonic() + timeout_s
    attempts = 0
    while True:
        attempts += 1
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except (OSError, websockets.exceptions.InvalidHandshake) as e:
            if time.monotonic() > t_end:
                return {"error": f"no live view on port {port} within {timeout_s} s ({attempts} attempts; "
                                 f"the last: {type(e).__name__}: {e})"}
            await asyncio.sleep(0.05)
    topics: dict[int, str] = {}
    counts: dict[str, list[int]] = {}
    async with ws:
        async for msg in ws:
            if isinstance(msg, str):
                m = json.loads(msg)
                if m["op"] == "advertise":
                    subs = []
                    for i, c in enumerate(m["channels"]):
                        topics[i] = c["topic"]
                        subs.append({"id": i, "channelId": c["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                _op, sub, _t = struct.unpack_from("<BIQ", msg)
                c = counts.setdefault(topics.get(sub, "?"), [0, 0])
                c[0] += 1
                c[1] += len(msg)
    return {"subprotocol": ws.subprotocol, "messages": {t: c[0] for t, c in counts.items()},
            "bytes": {t: c[1] for t, c in counts.items()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("port", type=int)
    ap.add_argument("--timeout", type=float, default=120.0, metavar="S", help="how long to wait for the server")
    a = ap.parse_args()
    print(json.dumps(asyncio.run(listen(a.port, a.timeout))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
