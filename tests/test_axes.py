"""Several axes on one bus: configs, the CAN FD window and answer, the bus budget and its
arbitration model, lockstep isolation of the axes, and the host and the emulator across processes
(a host killed, a drive killed, `hil tune --nodes`).

In-process runs use python-can's virtual bus (a channel per test); the cross-process ones run
`firmware-sim` and `hil` over udp_multicast inside this module's network namespace (needs root
and `ip netns`). Timeouts are hang guards, never speed checks.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from helpers import HANG_S, kill_mid_run, netns_cmd, stop
from helpers import netns_popen as _popen

from firmware_sim.axes import SharedBus, run_axes, run_realtime
from firmware_sim.drive import Drive
from hil.config import ConfigError, axis_view, build_run, load_bench, select_nodes
from hil.host.axes import Hosts
from hil.host.drive_process import open_bus
from hil.host.link import DriveLost
from hil.protocol import codec as P
from hil.protocol.budget import axes_contention_s, frame_time_s, frames_time_s, window_frames_spec
from hil.runs.bench import spawn_drive

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ARM6 = ROOT / "configs/bench/arm6-lockstep-fd.yaml"
AXES2 = ROOT / "configs/bench/axes2-lockstep-virtual.yaml"
AXES2_RT = "configs/bench/axes2-realtime-netns.yaml"


def _channel() -> str:
    return f"axes-{uuid.uuid4().hex[:8]}"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bench.yaml"
    p.write_text(text)
    return p


# ------------------------------------------------------------------------------------------ configs

def test_axes_get_their_runs_nodes_and_staggered_instants():
    bench = load_bench(ARM6)
    axes = bench["axes"]
    assert [a["node_id"] for a in axes] == [1, 2, 3, 4, 5, 6]
    assert [a["run"]["seed"] for a in axes] == [1, 2, 3, 4, 5, 6]
    assert [a["run"]["scenario"]["name"] for a in axes] == ["doc", "doc", "thermal", "noc", "noc", "payload"]
    assert axes[1]["run"]["motor"]["J"] == pytest.approx(1.265e-3) and axes[5]["run"]["motor"]["J"] == 5.06e-4
    dt, period = 5e-6, 5e-3
    offsets = [a["window_offset_s"] for a in axes]
    assert offsets[0] == 0.0 and len(set(offsets)) == 6 and all(0 <= o < period for o in offsets)
    assert all(abs(o / dt - round(o / dt)) < 1e-6 for o in offsets)
    # placed where the bus delays each least: no worse in all than the even i / n stagger
    even = [{**a, "window_offset_s": round(i * period / 6 / dt) * dt} for i, a in enumerate(axes)]
    assert sum(a["contention_s"] for a in axes) <= sum(axes_contention_s(bench["link"], even)) + 1e-12
    first = axes[0]["run"]["tuner"]["first_tuning_s"]
    for a in axes:   # the offset moves the axis's tuning instants
        assert a["run"]["tuner"]["first_tuning_s"] == pytest.approx(first + a["window_offset_s"])
    # the top level is the first axis (what one-axis code reads)
    assert bench["node_id"] == 1 and bench["run"] is axes[0]["run"]
    view = axis_view(bench, 4)
    assert view["node_id"] == 4 and view["run"]["seed"] == 4 and view["contention_s"] == axes[3]["contention_s"]
    # a single-axis config is a config with one axis, no contention
    one = load_bench(ROOT / "configs/bench/lockstep-virtual.yaml")
    assert len(one["axes"]) == 1 and one["contention_s"] == 0.0 and one["axes"][0]["window_offset_s"] == 0.0


def test_seed_on_the_command_line_gives_axis_i_seed_plus_i():
    bench = load_bench(ARM6, seed=10)
    assert [a["run"]["seed"] for a in bench["axes"]] == [10, 11, 12, 13, 14, 15]


def test_selecting_nodes_keeps_their_runs_and_recomputes_contention():
    bench = load_bench(ARM6)
    two = select_nodes(bench, [3, 6])
    assert [a["node_id"] for a in two["axes"]] == [3, 6]
    assert two["axes"][0]["window_offset_s"] == bench["axes"][2]["window_offset_s"]
    alone = select_nodes(bench, [3])
    assert alone["axes"][0]["contention_s"] == 0.0 < bench["axes"][2]["contention_s"]
    with pytest.raises(ConfigError, match=r"node\(s\) \[9\] not among the config's axes \[1, 2, 3, 4, 5, 6\]"):
        select_nodes(bench, [3, 9])
    # a single-axis config: one node id is its node id
    assert load_bench(ROOT / "configs/bench/lockstep-virtual.yaml", nodes=[5])["node_id"] == 5


@pytest.mark.parametrize("body, where, reason", [
    ("axes: [{node_id: 1}, {node_id: 1}]", "axes[1].node_id", "already another axis's"),
    ("axes: [{node_id: 1, speed: 3}]", "axes[0].speed", "unknown field"),
    ("axes: [{seed: 1}]", "axes[0].node_id", "missing required field"),
    ("axes: [{node_id: 64}]", "axes[0].node_id", ""),
    ("axes: []", "axes", "non-empty list"),
    ("node_id: 0\naxes: [{node_id: 1}]", "node_id", "gives each axis its node_id"),
    ("axes: [{node_id: 1}, {node_id: 2, set: [tuner.dt_s=1.0e-5]}]", "tuner.prediction.dt_s",
     "(in axes[1]'s run)"),
    ("axes: [{node_id: 1}, {node_id: 2, set: [tuner.dt_s=2.5e-5]}]", "axes[1].run.tuner.dt_s", "one clock"),
    ("axes: [{node_id: 1}, {node_id: 2, window_offset_s: 0.006}]", "axes[1].window_offset_s", "under the period"),
    ("axes: [{node_id: 1}, {node_id: 2, window_offset_s: 1.0e-6}]", "axes[1].window_offset_s", "whole number"),
    ("axes: [{node_id: 1, set: motor.J=1}]", "axes[0].set", "list of"),
])
def test_a_bad_axes_config_names_the_field_and_the_reason(tmp_path, body, where, reason):
    text = f"run: {{motor: bldc, scenario: noc, tuner: catscg}}\n{body}\nbus: virtual\n"
    with pytest.raises(ConfigError) as e:
        load_bench(_write(tmp_path, text))
    assert where in str(e.value) and reason in str(e.value)


# ------------------------------------------------------------------------------------------ CAN FD frames

def test_the_fd_window_carries_the_classic_window_bit_for_bit_and_the_last_ack():
    codec = P.Codec(5)
    rng = np.random.default_rng(7)
    for _ in range(300):
        n1 = int(rng.integers(2, 12))
        states = np.column_stack([rng.uniform(0, 6.2, n1), rng.uniform(-220, 220, n1), rng.uniform(-170, 170, n1),
                                  rng.uniform(-170, 170, n1), rng.uniform(-5, 5, n1)])
        u = rng.uniform(-260, 260, n1 - 1)
        seq, end = int(rng.integers(0, 65536)), int(rng.integers(0, 2**32))
        ack = (int(rng.integers(0, 65536)), int(rng.integers(0, 4)), int(rng.integers(0, 2**32)))
        fd = P.window_frames(codec, seq, end, states, u, False, fd=True, ack=ack)
        assert [(m.is_fd, m.is_extended_id, len(m.data)) for m in fd] == [(True, True, 64)] * 2
        windows = []
        for frames in (P.window_frames(codec, seq, end, states, u, False), fd):
            asm = P.WindowAssembler()
            got = [asm.feed(codec.decode(m)) for m in frames]
            windows.append(got[-1])
        a, b = windows
        assert b is not None and (a.seq, a.end_sample, a.clip_flags) == (b.seq, b.end_sample, b.clip_flags)
        assert np.array_equal(a.states, b.states) and np.array_equal(a.u, b.u)
        head = codec.decode(fd[0]).signals
        assert (head["Fd_Ack_Count"], head["Fd_Ack_Seq"], head["Fd_Ack_Result"], head["Fd_Effect_Sample"]) == (1, *ack)


def test_an_fd_window_missing_a_part_is_incomplete_and_counted():
    codec = P.Codec(0)
    states, u = np.zeros((11, 5)), np.zeros(10)
    w = [P.window_frames(codec, s, 1000 * s, states, u, False, fd=True) for s in range(4)]
    asm = P.WindowAssembler()
    out = [asm.feed(codec.decode(m)) for m in (w[0][0], w[0][1], w[1][0], w[2][1], w[3][0], w[3][1])]
    assert [o.seq for o in out if o is not None] == [0, 3]
    assert asm.take_incomplete() == [1, 2] and asm.incomplete_windows == 2 and asm.frames_lost() == 2


def _fd_drive(tmp_path, quantization="wire"):
    text = ("run: {motor: bldc, scenario: noc, tuner: catscg, seed: 1}\nbus: {interface: virtual, channel: "
            f"{_channel()}}}\nnode_id: 3\ntime_mode: realtime\nlink: {{frames: fd, data_bitrate: 5000000, "
            f"quantization: {quantization}, gains_take_effect: on_arrival}}\n")
    bench = load_bench(_write(tmp_path, text))
    bus = can.Bus(**bench["bus"])
    host = can.Bus(**bench["bus"])
    drive = Drive(bench, bus)
    drive.state = P.CLOSED_LOOP
    return drive, host, P.Codec(3)


def _recv_all(bus) -> list[P.Frame]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        f = P.Codec(3).decode(m, sender="Drive")
        if f is not None:
            out.append(f)
    return out


def test_answer_fd_sets_numbered_gains_once_and_a_bare_set_vel_gains_still_works(tmp_path):
    drive, host, codec = _fd_drive(tmp_path)
    try:
        host.send(codec.encode("Answer_FD", {"Ans_Window_Seq": 0, "Ans_Keep_Gains": 0, "Ans_Gains_Seq": 4,
                                             "Ans_Kp": 12.5, "Ans_Ki": 150.0}))
        drive.poll(0.5)
        assert drive.runner.gains.tolist() == [12.5, 150.0] and drive.last_seq == 4
        # the acknowledgement rides in the next window's first frame, not in a Gains_Ack of its own
        assert not [f for f in _recv_all(host) if f.signals.get("Drive_Mux") == P.MUX_ACK]
        drive.send_window()
        head = [f for f in _recv_all(host) if f.name == "Capture_FD" and f.signals["Fd_Part"] == 0][0].signals
        assert (head["Fd_Ack_Count"], head["Fd_Ack_Seq"], head["Fd_Ack_Result"]) == (1, 4, P.ACK_APPLIED)
        # the same answer again (a repeat on the bus) is not newer: dropped
        host.send(codec.encode("Answer_FD", {"Ans_Window_Seq": 0, "Ans_Keep_Gains": 0, "Ans_Gains_Seq": 4,
                                             "Ans_Kp": 99.0, "Ans_Ki": 99.0}))
        drive.poll(0.5)
        assert drive.runner.gains.tolist() == [12.5, 150.0] and drive.counters["stale_gains"] == 1
        # out-of-bounds gains: refused with an Error_Report and a not-applied acknowledgement
        host.send(codec.encode("Answer_FD", {"Ans_Window_Seq": 1, "Ans_Keep_Gains": 0, "Ans_Gains_Seq": 5,
                                             "Ans_Kp": 500.0, "Ans_Ki": 1.0}))
        drive.poll(0.5)
        assert drive.runner.gains.tolist() == [12.5, 150.0]
        assert [f.signals["Error_Code"] for f in _recv_all(host) if f.signals.get("Drive_Mux") == P.MUX_ERROR] == [
            P.OUT_OF_BOUNDS]
        assert list(drive.ack_outbox)[-1][:2] == (5, P.ACK_OUT_OF_BOUNDS)
        # a host with ODrive's layout alone: a bare Set_Vel_Gains on a fresh FD drive applies
        fresh, host2, _ = _fd_drive(tmp_path)
        try:
            host2.send(codec.encode("Set_Vel_Gains", {"Vel_Gain": 7.0, "Vel_Integrator_Gain": 70.0}))
            fresh.poll(0.5)
            assert fresh.runner.gains.tolist() == [7.0, 70.0]
        finally:
            fresh.bus.shutdown()
            host2.shutdown()
    finally:
        drive.bus.shutdown()
        host.shutdown()


# ------------------------------------------------------------------------------------------ budget

def test_the_six_axis_arm_fits_the_bus_with_worst_case_stuffing():
    r = subprocess.run([str(BIN / "hil"), "budget", "--config", str(ARM6), "--json"], capture_output=True, text=True,
                       timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["axes"]) == 6 and out["total_load_pct"] <= 80.0
    assert out["total_load_pct"] == pytest.approx(sum(a["load_pct"] for a in out["axes"]))
    # the window is two 64-byte FD frames per axis and period, the answer one 24-byte frame
    w = out["messages"]["Capture window (FD 64 B, 29-bit)"]
    assert w["frames_per_s"] == pytest.approx(6 * 2 / 5e-3)
    assert w["frame_us"] == pytest.approx(1e6 * frame_time_s(64, 1e6, extended=True, fd=True, data_bitrate=5e6))
    assert "Gains_Ack" not in out["messages"]   # (it rides in the window)
    # classic CAN cannot carry six axes with gains at the instant: said, not crashed
    assert out["other"]["frames"] == "classic" and "error" in out["other"]


def test_contention_waits_out_every_lower_node_window_it_meets():
    link = load_bench(ARM6)["link"]
    run = build_run(None)
    window = frames_time_s(link, window_frames_spec(link, 11))
    longest = frame_time_s(64, 1e6, extended=True, fd=True, data_bitrate=5e6)
    same = [{"node_id": n, "run": run, "window_offset_s": 0.0} for n in (1, 2)]
    c1, c2 = axes_contention_s(link, same)
    assert c1 == pytest.approx(longest)   # the lowest id waits only for a frame already on the bus
    # captured at the same instant, node 2's window goes after node 1's (lower id wins) and its
    # periodic frames: at least the whole window later
    assert c2 >= window + longest - 1e-12
    # far apart (half a period), node 2 meets none of node 1's window or answer
    apart = [{"node_id": 1, "run": run, "window_offset_s": 0.0}, {"node_id": 2, "run": run, "window_offset_s": 2.5e-3}]
    assert axes_contention_s(link, apart)[1] == pytest.approx(longest)
    # the order of the list does not matter, the node ids do
    assert axes_contention_s(link, same[::-1]) == [c2, c1]


# ------------------------------------------------------------------------------------------ lockstep isolation

def _serve(bench: dict) -> tuple[dict, dict]:
    """Drive (a thread, every axis) and host (a tuner per axis) in this process: (the hosts'
    summary, node -> the emulator's Drive). The hosts are made first, as `hil bench` makes them:
    their tuners compile on a fresh numba cache, longer than the drive's 30 s wait for a start."""
    bus = open_bus(bench, host=True)
    drive = None
    try:
        hosts = Hosts(bench, bus)
        drive, out = spawn_drive(bench, "", [], None)
        hosts.attach()
        hosts.start()
        hosts.run()
        s = hosts.summary()
    finally:
        bus.shutdown()
        if drive is not None:
            drive.join(HANG_S)
    return s, out["drives"]


def _run_in_process(bench: dict) -> dict:
    """node -> ISE of a run with no miss and no frame lost."""
    s, drives = _serve(bench)
    assert all(a["done"] and a["deadline_misses"] == 0 and a["frames"]["lost"] == 0 for a in s["axes"]), s
    return {node: d.runner.ise for node, d in drives.items()}


@pytest.mark.parametrize("exact", [True, False])
def test_each_axis_of_six_runs_bit_for_bit_as_it_runs_alone(exact):
    """Lockstep isolation: each axis's ISE in the six-axis run equals the same axis run alone,
    bit for bit: with quantisation and latency modelling off; and with both on, when the axis
    alone is given the answer latency it had among the six (its own frames plus the lower node
    ids' that win the bus ahead of it: the only way one axis reaches another in lockstep).
    Alone with no contention at all, the ISE moves by the tuner's sensitivity to its window's
    instant (docs/axes.md)."""
    sets = ["link.quantization=exact", "link.model_latency=false"] if exact else []
    full = load_bench(ARM6, sets + [f"bus.channel={_channel()}"])
    six = _run_in_process(full)
    assert sorted(six) == [1, 2, 3, 4, 5, 6] and len(set(six.values())) == 6
    for a in full["axes"]:
        node = a["node_id"]
        alone = load_bench(ARM6, sets + [f"bus.channel={_channel()}"], nodes=[node])
        assert alone["contention_s"] == 0.0 and (a["contention_s"] > 0) is not exact
        alone["contention_s"] = alone["axes"][0]["contention_s"] = a["contention_s"]
        assert _run_in_process(alone)[node] == six[node], node


# ------------------------------------------------------------------------------------------ across processes

def _firmware_sim(netns: str, log: Path, *extra: str) -> subprocess.Popen:
    return _popen(netns, str(BIN / "firmware-sim"), "--config", AXES2_RT, "--log", str(log), *extra)


def test_host_killed_every_axis_falls_back_and_keeps_regulating(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, log, "--set", "link.watchdog_timeout_s=0.2")
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", AXES2_RT, "--json")
    out, err = kill_mid_run(log, drive, host, "host", 1.0)
    assert drive.returncode == 0, err
    s = json.loads(out.strip().splitlines()[-1])
    assert [a["node_id"] for a in s["axes"]] == [1, 2]
    for a in s["axes"]:
        assert a["started"] and a["fallback"] is True and a["samples"] == 600_000, a
        assert 0 < a["fallback_step"] < a["samples"]
        # regulating on the held gains to the end: a stopped drive would be off by the reference
        # itself (100-150 rad/s); the PI loop on held gains stays within a few rad/s under DOC
        # (node 1) and within about 11 rad/s through the payload's J x3 (node 2, measured)
        assert a["rms_error_after_fallback"] is not None and a["rms_error_after_fallback"] < 25.0, a
    assert log.read_text().count("watchdog: no host frame") == 2


def test_drive_killed_the_host_stops_naming_the_silent_nodes(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, log)
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", AXES2_RT, "--json", "--set", "link.drive_timeout_s=1.0")
    out, err = kill_mid_run(log, drive, host, "drive", 0.5)
    assert host.returncode == 1 and out == "", (out, err)
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("hil bench: drive(s) at node(s) 1, 2 silent") and "silent for more than 1.0 s" in last


def test_tune_nodes_picks_axes_and_a_missing_node_is_named_while_the_others_run(netns, tmp_path):
    """The emulator has node 1 only; `hil tune --nodes 1,2` tunes node 1 to its end and names node 2."""
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, log, "--nodes", "1")
    try:
        r = subprocess.run(netns_cmd(netns, str(BIN / "hil"), "tune", "--config", AXES2_RT, "--nodes", "1,2",
                                      "--json", "--set", "link.attach_timeout_s=2.0"),
                           capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
        d_out, _ = drive.communicate(timeout=HANG_S)
    finally:
        stop(drive)
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    one = [a for a in out["axes"] if a["node_id"] == 1][0]
    assert one["done"] and one["cycles"] > 0 and one["windows"] == 600
    assert list(out["lost_nodes"]) == ["2"] and "no heartbeat" in out["lost_nodes"]["2"]
    assert "node(s) 2 lost" in r.stderr
    d = json.loads(d_out.strip().splitlines()[-1])   # one axis emulated: its own summary
    assert d["node_id"] == 1 and d["started"] and d["windows"] == 600


def test_a_config_of_several_axes_on_a_fresh_bus_reports_every_node(tmp_path):
    """hil bench on the two-axis classic config: JSON totals and one entry per node."""
    r = subprocess.run([str(BIN / "hil"), "bench", "--config", str(AXES2), "--spawn-drive", "--json", "--set",
                        f"bus.channel={_channel()}"], capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [a["node_id"] for a in out["axes"]] == [1, 2]
    for a in out["axes"]:
        assert a["cycles"] == 600 and a["deadline_misses"] == 0 and a["frames"]["lost"] == 0
        assert a["ise_after_startup"] is not None and 0 < a["ise_after_startup"] < a["ise"]
        assert a["drive"]["fallback"] is False
    assert out["cycles"] == 1200 and out["frames"]["tx"] == sum(a["frames"]["tx"] for a in out["axes"])
    assert out["bus_load_pct"] == pytest.approx(sum(a["bus_load_pct"] for a in out["axes"]))
    assert out["done"] and out["lost_nodes"] == {}


def test_shared_bus_sorts_frames_to_their_axes():
    ch = _channel()
    bus, peer = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        shared = SharedBus(bus, [1, 2])
        ports = {n: shared.port(n) for n in (1, 2)}
        for node in (2, 1, 7, 2):
            peer.send(P.Codec(node).encode("Clear_Errors"))
        time.sleep(0.05)
        got = {n: [] for n in (1, 2)}
        for n in (1, 2):
            while (m := ports[n].recv(0.0)) is not None:
                got[n].append(P.split_id(m.arbitration_id)[0])
        assert got == {1: [1], 2: [2, 2]} and shared.foreign == 1
    finally:
        bus.shutdown()
        peer.shutdown()


def test_run_axes_with_no_host_reports_every_axis_not_started():
    bench = load_bench(AXES2, [f"bus.channel={_channel()}"])
    bus = can.Bus(**bench["bus"])
    try:
        shared = SharedBus(bus, [1, 2])
        drives = [Drive(axis_view(bench, n), shared.port(n)) for n in (1, 2)]
        out = run_axes(drives, start_timeout_s=0.2)
    finally:
        bus.shutdown()
    assert out["started"] is False and [a["started"] for a in out["axes"]] == [False, False]
    assert [a["node_id"] for a in out["axes"]] == [1, 2]


def test_in_real_time_each_axis_plant_runs_only_to_its_own_events():
    """Real time, two axes on one bus and no host: each plant is advanced (one numba call) only to
    its own events (its periodic ticks, its end), not also to every event of the other axis, and
    both run their whole scenario."""
    bench = load_bench(AXES2, [f"bus.channel={_channel()}", "time_mode=realtime", "scenario.duration_s=0.06"])
    bus = can.Bus(**bench["bus"])
    moves: dict[int, list[int]] = {1: [], 2: []}
    try:
        shared = SharedBus(bus, [1, 2])
        drives = [Drive(axis_view(bench, n), shared.port(n)) for n in (1, 2)]
        for d in drives:
            def advance_to(k_target, r=d.runner, node=d.codec.node, inner=d.runner.advance_to):
                if min(k_target, r.n_steps) > r.k:
                    moves[node].append(min(k_target, r.n_steps))
                inner(k_target)
            d.runner.advance_to = advance_to
            d.state = P.CLOSED_LOOP
        run_realtime(drives)
    finally:
        bus.shutdown()
    assert len({d.tick_phase_steps % d.tick_steps for d in drives}) == 2   # (their ticks apart)
    for d in drives:
        r = d.runner
        own = {k for k in range(r.n_steps) if (k - d.tick_phase_steps) % d.tick_steps == 0} | {r.n_steps}
        assert r.done and len(moves[d.codec.node]) >= 5 and set(moves[d.codec.node]) <= own, d.codec.node


def test_the_shipped_multi_axis_configs_load():
    for path in ("arm6-lockstep-fd.yaml", "axes2-lockstep-virtual.yaml", "axes2-realtime-netns.yaml"):
        bench = load_bench(ROOT / "configs/bench" / path)
        assert len(bench["axes"]) >= 2
        assert yaml.safe_load((ROOT / "configs/bench" / path).read_text())["axes"]


def test_a_host_silence_puts_every_axis_in_fallback_within_its_timeout_and_each_resumes():
    """Lockstep, both axes, the fault layer silencing every host frame for 150 ms at 1.5 s: each
    axis's watchdog trips one timeout after the last host frame it heard (within a period) and
    tuning resumes on each after the host clears it."""
    at, length = 1.5, 0.15
    bench = load_bench(AXES2, [f"bus.channel={_channel()}", f"faults.host_to_drive.silence.at_s={at}",
                               f"faults.host_to_drive.silence.for_s={length}"])
    s, drives = _serve(bench)
    dt, wd, period = 5e-6, bench["link"]["watchdog_timeout_s"], 5e-3
    assert s["done"] and s["faults"]["host_to_drive"]["silenced"] > 0
    for node, d in drives.items():
        assert d.fallback_step is not None and not d.fallback, node      # fell back, and was cleared
        # the last host frame it heard: its last answer before the fallback (gains applied on arrival)
        heard = max(k for _seq, k, _kp, _ki in d.applied if k < d.fallback_step) * dt
        assert at - period < heard and heard + wd < d.fallback_step * dt <= heard + wd + period, (node, heard)
        after = [k for _seq, k, _kp, _ki in d.applied if k * dt > at + length]
        assert after and min(after) * dt < at + length + 0.1, node      # tuning again soon after
    assert all(a["clear_errors_sent"] >= 1 for a in s["axes"])


# ---------------------------------------------------------------------------------- a drive process still starting

def _attach_with(starting, heartbeat_after_s: float | None):
    """Hosts.attach on a virtual bus with a 0.2 s attach timeout; a peer sends node 1's heartbeat
    after heartbeat_after_s (None: never). The exception attach raised, or None."""
    channel = _channel()
    bench = load_bench(ROOT / "configs/bench/lockstep-virtual.yaml",
                       [f"bus.channel={channel}", "link.attach_timeout_s=0.2"])
    bus, peer = open_bus(bench, host=True), can.Bus(interface="virtual", channel=channel)
    beat = P.Codec(bench["node_id"]).encode("Heartbeat", {"Axis_Error": 0, "Axis_State": 1, "Motor_Error_Flag": 0,
                                                         "Encoder_Error_Flag": 0, "Controller_Error_Flag": 0,
                                                         "Trajectory_Done_Flag": 0})
    sender = None
    if heartbeat_after_s is not None:
        sender = threading.Timer(heartbeat_after_s, lambda: [peer.send(beat) for _ in range(3)])
        sender.start()
    try:
        Hosts(bench, bus).attach(starting=starting)
        return None
    except Exception as e:   # noqa: BLE001 - the test looks at which
        return e
    finally:
        if sender is not None:
            sender.join()
        bus.shutdown()
        peer.shutdown()


def test_attach_waits_for_a_drive_process_it_started_while_that_process_runs():
    """A spawned drive on a fresh numba cache compiles its kernels before its first heartbeat (a
    minute on the slower machines, under mlockall): attach waits while the process runs, past
    link.attach_timeout_s; it fails at once when the process has exited, and without a process
    it fails after the timeout, as before (the runs of a fresh clone's first `bench_realtime.py`
    had failed so: no heartbeat within 10 s, the drive's log empty)."""
    assert _attach_with(lambda: None, heartbeat_after_s=0.8) is None                # running: waited for
    gone = _attach_with(lambda: 1, heartbeat_after_s=None)
    assert isinstance(gone, DriveLost) and "exited (code 1)" in str(gone)
    silent = _attach_with(None, heartbeat_after_s=None)
    assert isinstance(silent, DriveLost) and "no drive heartbeat" in str(silent)
