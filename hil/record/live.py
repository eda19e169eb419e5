"""The live view: the record's channels served over the Foxglove WebSocket protocol while a run goes.

`hil bench --live [HOST:]PORT` and `hil tune --live` (default 127.0.0.1:8765) run it in the
recorder's writer process (hil.record.sink), so it never costs the run's process a deadline: the
run queues what happened as it does for a record, and the writer both writes the file (with
--record) and publishes each message to the clients subscribed to its channel. Built on the
official foxglove-sdk (`foxglove.start_server`, `foxglove.Channel`): messages go out as the same
JSON as the record, with the same jsonschema schemas. Nothing is serialised for a channel no
client subscribes to; a slow client loses its oldest messages (the SDK's per-client backlog),
never the run. The Foxglove app connects to ws://127.0.0.1:8765.
"""

from __future__ import annotations

import ipaddress
import json
import sys
import threading
import time

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
BACKLOG = 4096        # messages buffered per client before the oldest are dropped
LINGER_S = 0.5        # at the end, how long the clients get to take what is queued for them


def parse_address(text: str | None) -> tuple[str, int]:
    """(host, port) of "[HOST:]PORT" (None or "": the default); a clear error for anything else."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = DEFAULT_HOST, text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--live {text!r}: expected [HOST:]PORT, e.g. 8765 or 127.0.0.1:8765") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--live {text!r}: port {p} is not in 0..65535")
    return host, p


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Subscriptions:
    """foxglove.websocket.ServerListener: how many clients subscribe to each channel id; each
    subscription is announced on stdout ("subscribed TOPIC"), for Recorder.wait_for_client."""

    def __init__(self):
        self.count: dict[int, int] = {}
        self._lock = threading.Lock()   # (the SDK calls back from its own threads)

    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self.count[channel.id] = self.count.get(channel.id, 0) + 1
            print(f"subscribed {channel.topic}", flush=True)

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            self.count[channel.id] = max(0, self.count.get(channel.id, 0) - 1)


class LiveServer:
    """A Foxglove WebSocket server with one channel per record channel (topic -> jsonschema)."""

    def __init__(self, host: str, port: int, channels: dict[str, dict], name: str = "hil-bench"):
        import foxglove

        self._context = foxglove.Context()
        self._subs = _Subscriptions()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self._context,
                                            server_listener=self._subs, message_backlog_size=BACKLOG)
        self.host, self.port = host, self.server.port
        self._channels = {}
        for topic, schema in channels.items():
            s = foxglove.Schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            self._channels[topic] = foxglove.Channel(topic, schema=s, message_encoding="json", context=self._context)
        self._ids = {topic: ch.id() for topic, ch in self._channels.items()}
        self.published = 0

    def wants(self, topic: str) -> bool:
        """Whether some client subscribes to topic (else its messages need not be made at all)."""
        cid = self._ids.get(topic)
        return cid is not None and self._subs.count.get(cid, 0) > 0

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self._channels[topic].log(data, log_time=log_time_ns)
        self.published += 1

    def stop(self) -> None:
        """Stop serving, once the clients have had LINGER_S to take what is queued for them (the
        SDK sends from its own threads and has no flush)."""
        if any(self._subs.count.values()):
            time.sleep(LINGER_S)
        self.server.stop()


def announce(host: str, port: int) -> None:
    """Say where the live view listens, and warn when that is beyond this machine."""
    print(f"hil: live view on ws://{host}:{port} (Foxglove: Open connection, Foxglove WebSocket)", file=sys.stderr)
    if not is_loopback(host):
        print(f"hil: warning: the live view binds to {host}, not loopback: anyone who can reach this machine "
              f"on port {port} can watch the run", file=sys.stderr)
