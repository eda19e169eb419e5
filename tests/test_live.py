"""The live view (hil bench --live): the record's channels over the Foxglove WebSocket protocol,
spoken by a real client (the `websockets` package) to the real server of foxglove-sdk."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import websockets

from hil.cli import main
from hil.record.live import LiveServer, announce, parse_address
from hil.record.reader import read_log
from hil.record.schemas import CHANNELS
from hil.record.sink import Sink
from hil.record.writer import Recorder

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
HANG_S = 300.0     # a guard against a hung process, never a speed check
SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _client(port: int, topics: list[str], out: dict, ready: threading.Event | None = None,
                  until: float = HANG_S) -> None:
    """Connect (retrying while the server starts), read serverInfo and advertise, subscribe to
    topics, and collect each message-data frame's JSON by topic until the server closes."""
    t_end = time.monotonic() + until
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None)
            break
        except OSError:
            if time.monotonic() > t_end:
                raise
            await asyncio.sleep(0.05)
    out["subprotocol"] = ws.subprotocol
    by_sub: dict[int, str] = {}
    async with ws:
        async for msg in ws:
            if isinstance(msg, str):
                m = json.loads(msg)
                out.setdefault("ops", []).append(m["op"])
                if m["op"] == "advertise":
                    ids = {c["topic"]: c for c in m["channels"]}
                    out["advertised"] = {t: (c["schemaName"], c["encoding"], c.get("schemaEncoding")) for t, c in
                                         ids.items()}
                    subs = [{"id": i, "channelId": ids[t]["id"]} for i, t in enumerate(topics)]
                    by_sub = {i: t for i, t in enumerate(topics)}
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    if ready is not None:
                        await asyncio.sleep(0.2)   # (the server takes the subscription in)
                        ready.set()
            else:
                op, sub, log_time = struct.unpack_from("<BIQ", msg)
                assert op == 0x01   # message data
                out.setdefault(by_sub[sub], []).append((log_time, json.loads(msg[13:])))


def test_bench_live_serves_the_runs_cycles_and_truth(tmp_path):
    port, rec = _free_port(), tmp_path / "run.mcap"
    bench = subprocess.Popen([str(BIN / "hil"), "bench", "--config", "configs/bench/lockstep-virtual.yaml",
                              "--spawn-drive", "--record", str(rec), "--live", f"127.0.0.1:{port}",
                              "--live-wait", "120", "--json"], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    got: dict = {}
    try:
        asyncio.run(asyncio.wait_for(_client(port, ["/tuner/cycles", "/plant/truth"], got), HANG_S))
        out, err = bench.communicate(timeout=HANG_S)
    finally:
        if bench.poll() is None:
            bench.kill()
    assert bench.returncode == 0, err
    assert f"live view on ws://127.0.0.1:{port}" in err
    summary = json.loads(out)
    assert summary["live"] == f"ws://127.0.0.1:{port}"
    assert got["subprotocol"] == SUBPROTOCOL and got["ops"][:2] == ["serverInfo", "advertise"]
    assert set(got["advertised"]) == set(CHANNELS)
    assert got["advertised"]["/tuner/cycles"] == ("hil.TunerCycle", "json", "jsonschema")
    log = read_log(rec)
    recorded = {c["step"]: (c["kp"], c["ki"]) for c in log.topic("/tuner/cycles")}
    live = {c["step"]: (c["kp"], c["ki"]) for _t, c in got["/tuner/cycles"]}
    assert len(live) == len(recorded) == summary["cycles"] == 600    # the client waited for by --live-wait
    assert live == recorded
    w = [r["w"] for r in log.topic("/plant/truth")]
    live_w = [r["w"] for _t, r in got["/plant/truth"]]
    assert len(live_w) == 3000 and min(w) <= min(live_w) and max(live_w) <= max(w)


def test_nothing_is_serialised_for_a_channel_no_client_subscribes_to():
    """A live-only sink (no file) publishes only what a client subscribes to; before any client,
    nothing at all."""
    server = LiveServer("127.0.0.1", 0, CHANNELS)
    sink = Sink(None, 0, 1 << 14, "vcan0", live=server)
    frame = ("frame", "tx", 0x01B, bytes(8), 0, 8, "vcan0", "Set_Vel_Gains",
             {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 2.0}, 1.0)
    try:
        for _ in range(10):
            sink.handle(frame)
        assert server.published == 0 and not sink.wants("/can/frames")
        got, ready = {}, threading.Event()
        th = threading.Thread(target=lambda: asyncio.run(_client(server.port, ["/can/signals"], got, ready)))
        th.start()
        assert ready.wait(HANG_S)
        for _ in range(5):
            sink.handle(frame)
            sink.handle(("json", "/faults", {"t": 0.0, "kind": "dropped"}, 1))
        assert sink.wants("/can/signals") and not sink.wants("/can/frames") and not sink.wants("/faults")
        assert server.published == 5    # the five decoded frames, no raw frame, no fault
    finally:
        sink.finish()                   # (stops the server: the client's loop ends)
    th.join(HANG_S)
    signals = [m for _t, m in got["/can/signals"]]
    assert len(signals) == 5 and signals[0]["signals"] == {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 2.0}


def test_address_parsing_and_the_warning_beyond_loopback(capsys):
    assert parse_address(None) == parse_address("") == ("127.0.0.1", 8765)
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    with pytest.raises(ValueError, match=r"--live 'x': expected \[HOST:\]PORT"):
        parse_address("x")
    with pytest.raises(ValueError, match="port 70000 is not in 0..65535"):
        parse_address("70000")
    announce("127.0.0.1", 8765)
    assert "warning" not in capsys.readouterr().err
    announce("0.0.0.0", 8765)
    assert "binds to 0.0.0.0, not loopback: anyone who can reach this machine" in capsys.readouterr().err


def test_a_bad_address_or_a_taken_port_is_a_clear_error(capsys):
    assert main(["bench", "--config", str(ROOT / "configs/bench/lockstep-virtual.yaml"), "--live", "nope"]) != 0
    assert "--live 'nope': expected [HOST:]PORT" in capsys.readouterr().err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ValueError, match=rf"--live 127.0.0.1:{port}: the live view did not start: .+"):
            Recorder(None, live=f"127.0.0.1:{port}")


def test_tune_live_over_the_netns_bus_serves_the_tune(netns, tmp_path):
    """`hil tune --live` against a firmware-sim process, a client in the same namespace
    (benchmarks/live_client.py, subscribed to every channel): it sees each cycle the tune ran."""
    from helpers import netns_popen, stop

    port = 8765
    drive = netns_popen(netns, str(BIN / "firmware-sim"), "--config", "configs/bench/lockstep-netns.yaml",
                        "--set", "scenario.duration_s=0.5")
    client = netns_popen(netns, sys.executable, str(ROOT / "benchmarks/live_client.py"), str(port))
    tune = netns_popen(netns, str(BIN / "hil"), "tune", "--config", "configs/bench/lockstep-netns.yaml",
                       "--live", str(port), "--live-wait", "120", "--json")
    try:
        out, err = tune.communicate(timeout=HANG_S)
        seen, client_err = client.communicate(timeout=HANG_S)
    finally:
        stop(tune, drive, client)
    assert tune.returncode == 0, (err, seen, client_err)
    summary = json.loads(out)
    assert summary["live"] == f"ws://127.0.0.1:{port}" and "log" not in summary
    got = json.loads(seen)
    assert got["subprotocol"] == SUBPROTOCOL
    assert got["messages"]["/tuner/cycles"] == summary["cycles"] == 100
    assert got["messages"]["/can/frames"] == summary["frames"]["tx"] + summary["frames"]["rx"]
