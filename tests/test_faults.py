"""The fault layer (hil.bus.faults): its faults on real python-can virtual buses, as a python-can
interface of its own, and what the bench does under them in lockstep (the real drive, the real
host, the real tuner): incomplete windows never tuned on, lost answers counted, repeated and
reordered gains applied at most once and never after newer ones, a host silence or a flood that
trips the watchdog and a recovery after it, no gain outside its bounds, runs that repeat."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import uuid
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hil.bus.faults import FaultBus
from hil.config import ConfigError, load_bench
from hil.host.axes import run_one
from hil.host.axis import Host
from hil.host.drive_process import open_bus
from hil.protocol import codec as P
from hil.runs.bench import spawn_drive

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = ROOT / "configs/bench/lockstep-virtual.yaml"
TIMING = ("wall_s", "cycle_us", "answer_us", "cpu_steal_ms", "host", "drive")   # what differs run to run by nature


def _channel() -> str:
    return f"faults-{uuid.uuid4().hex[:8]}"


def _pair(faults: dict, **kw):
    """A fault bus (the host's side) and a plain peer on one virtual channel."""
    ch = _channel()
    fb = can.Bus(interface="faults", bus={"interface": "virtual", "channel": ch}, faults=faults, **kw)
    peer = can.Bus(interface="virtual", channel=ch)
    return fb, peer


def _drain(bus, timeout=0.0) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout)) is not None:
        out.append(m)
    return out


def _frames(n: int, aid: int = 0x1B) -> list[can.Message]:
    return [can.Message(arbitration_id=aid, data=i.to_bytes(4, "little") + bytes(4), is_extended_id=False)
            for i in range(n)]


def _index(m: can.Message) -> int:
    return int.from_bytes(bytes(m.data[:4]), "little")


# ------------------------------------------------------------------------------------------ the layer

def test_it_is_a_python_can_interface_and_names_bad_settings():
    fb, peer = _pair({"host_to_drive": {"drop_rate": 1.0}}, seed=3)
    try:
        assert isinstance(fb, FaultBus)
        for m in _frames(20):
            fb.send(m)
        assert _drain(peer) == []
        assert fb.summary()["host_to_drive"]["dropped"] == 20
    finally:
        fb.shutdown()
        peer.shutdown()
    with pytest.raises(ConfigError, match=r"faults.host_to_drive.drop_rate: must be a number >= 0 <= 1"):
        can.Bus(interface="faults", bus={"interface": "virtual", "channel": _channel()},
                faults={"host_to_drive": {"drop_rate": 1.5}})


def _delivered(faults: dict, seed: int, n: int = 2000) -> list[int]:
    fb, peer = _pair(faults, seed=seed)
    try:
        for m in _frames(n):
            fb.send(m)
        return [_index(m) for m in _drain(peer)]
    finally:
        fb.shutdown()
        peer.shutdown()


def test_drops_are_seeded_at_their_rate_and_in_bursts():
    a = _delivered({"host_to_drive": {"drop_rate": 0.1}}, seed=1, n=10_000)
    assert a == _delivered({"host_to_drive": {"drop_rate": 0.1}}, seed=1, n=10_000)      # repeatable
    assert a != _delivered({"host_to_drive": {"drop_rate": 0.1}}, seed=2, n=10_000)      # and seeded
    lost = 10_000 - len(a)
    assert abs(lost - 1000) < 5 * (10_000 * 0.1 * 0.9) ** 0.5      # binomial, 5 sigma
    # bursts: every loss takes 3 consecutive frames
    b = set(_delivered({"host_to_drive": {"drop_rate": 0.05, "drop_burst": 3}}, seed=1, n=5000))
    runs, run = [], 0
    for i in range(5000):
        if i in b:
            if run:
                runs.append(run)
            run = 0
        else:
            run += 1
    assert runs and all(r % 3 == 0 for r in runs[:-1] if r)


def test_duplicates_reorders_and_corruption():
    d = _delivered({"host_to_drive": {"duplicate_rate": 1.0}}, seed=1, n=50)
    assert d == [i for i in range(50) for _ in range(2)]
    r = _delivered({"host_to_drive": {"reorder_rate": 0.2, "reorder_window": 2}}, seed=4, n=2000)
    assert sorted(r[:-5]) != r[:-5] and len(set(r)) == len(r)       # reordered, nothing lost or repeated
    assert set(range(2000)) - set(r) <= set(range(1990, 2000))       # (the last held frames wait for later ones)
    assert all(j - i <= 3 for i, j in zip(r, sorted(r), strict=True))   # never more than 2 frames behind
    assert _delivered({"host_to_drive": {"corrupt_rate": 1.0}}, seed=1, n=30) == []   # CRC: lost
    fb, peer = _pair({"host_to_drive": {"corrupt_rate": 1.0, "corrupt_mode": "deliver"}}, seed=1)
    try:
        sent = _frames(30)
        for m in sent:
            fb.send(m)
        got = _drain(peer)
        flips = [bin(int.from_bytes(bytes(a.data), "little") ^ int.from_bytes(bytes(b.data), "little")).count("1")
                 for a, b in zip(sent, got, strict=True)]
        assert flips == [1] * 30 and fb.summary()["host_to_drive"]["corrupted_delivered"] == 30
    finally:
        fb.shutdown()
        peer.shutdown()


def test_silence_and_a_babbling_node_follow_the_clock():
    fb, peer = _pair({"drive_to_host": {"silence": {"at_s": 1.0, "for_s": 0.5}},
                      "babble": {"id": 0x005, "rate_hz": 20_000, "at_s": 2.0, "for_s": 0.01}}, seed=1)
    t = [0.0]
    fb.clock = lambda: t[0]
    try:
        got = {}
        for t[0] in (0.5, 1.0, 1.2, 1.5, 2.0):
            peer.send(can.Message(arbitration_id=0x09, data=bytes(8), is_extended_id=False))   # the drive's estimates
            got[t[0]] = len(_drain(fb, 0.05))
        assert got == {0.5: 1, 1.0: 0, 1.2: 0, 1.5: 1, 2.0: 0}   # silent for [1.0, 1.5); at 2.0 the flood starves id 9
        t[0] = 2.02
        fb.send(can.Message(arbitration_id=0x003, data=bytes(8), is_extended_id=False))   # a lower id wins
        flood = [m for m in _drain(peer) if m.arbitration_id == 0x005]
        assert len(flood) == 201 == fb.summary()["host_to_drive"]["babble_frames"]      # 20 kHz for 10 ms
        assert fb.summary()["drive_to_host"] == {"delivered": 2, "held": 0, "offered": 5, "silenced": 2, "starved": 1}
    finally:
        fb.shutdown()
        peer.shutdown()


@pytest.mark.parametrize("protocol", ["odrive-0.5", "odrive-0.6"])
def test_lockstep_lets_an_idle_drive_heartbeat_pass_unoffered(protocol):
    # before its run a lockstep drive heartbeats on the wall clock: those pass, neither offered nor
    # dropped; the heartbeats of its run (closed loop) and of its end (idle, done) take their faults
    fb, peer = _pair({"drive_to_host": {"drop_rate": 1.0}}, seed=1, lockstep=True, protocol=protocol)
    c = P.Codec(0, protocol)
    extra = {"Procedure_Result": 0} if protocol == "odrive-0.6" else \
        {"Motor_Error_Flag": 0, "Encoder_Error_Flag": 0, "Controller_Error_Flag": 0}
    try:
        for state, done in ((P.IDLE, 0), (P.CLOSED_LOOP, 0), (P.IDLE, 1)):
            peer.send(c.encode("Heartbeat", {"Axis_Error": 0, "Axis_State": state, "Trajectory_Done_Flag": done,
                                             **extra}))
        got = _drain(fb, 0.05)
        assert [c.decode(m).signals["Axis_State"] for m in got] == [P.IDLE]
        assert fb.summary()["drive_to_host"] == {"delivered": 0, "dropped": 2, "held": 0, "offered": 2}
    finally:
        fb.shutdown()
        peer.shutdown()


def test_lockstep_replaces_a_lost_cycle_done_by_a_sync():
    fb, peer = _pair({"host_to_drive": {"drop_rate": 1.0}}, seed=1, lockstep=True)
    c = P.Codec(0)
    try:
        fb.send(c.encode("Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 2.0}))
        fb.send(c.encode("Bench_Host", {"Host_Mux": P.HOST_CYCLE_DONE, "Done_Window_Seq": 41, "Keep_Gains": 0}))
        (m,) = _drain(peer)
        f = c.decode(m)
        assert f.name == "Lockstep_Sync" and f.signals["X_Sync_Window_Seq"] == 41
    finally:
        fb.shutdown()
        peer.shutdown()


# ------------------------------------------------------------------------------------------ the bench

def _bench_cli(*sets: str) -> dict:
    args = [str(BIN / "hil"), "bench", "--config", str(CONFIG), "--spawn-drive", "--json",
            "--set", f"bus.channel={_channel()}"]
    for s in sets:
        args += ["--set", s]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _comparable(out: dict) -> dict:
    return {k: v for k, v in out.items() if k not in TIMING}


@pytest.mark.parametrize("direction", ["drive_to_host", "host_to_drive"])
def test_one_percent_lost_repeats_bit_for_bit_and_is_counted(direction):
    a = _bench_cli(f"faults.{direction}.drop_rate=0.01")
    b = _bench_cli(f"faults.{direction}.drop_rate=0.01")
    assert _comparable(a) == _comparable(b)          # everything but the wall clock's figures
    assert a["drive"]["ise"] == b["drive"]["ise"]
    assert a["done"] and a["sim_s"] == 3.0 and a["faults"][direction]["dropped"] > 0
    if direction == "drive_to_host":
        assert a["incomplete_windows"] > 0 and a["cycles"] == 600 - a["incomplete_windows"] - a["clipped_windows"]
        assert a["frames"]["lost"] > 0
    else:   # each lost answer is counted: unacknowledged gains are deadline misses
        assert a["unacked"] > 0 and a["deadline_misses"] == a["unacked"] and a["incomplete_windows"] == 0
    assert a["drive"]["rejected"] == 0 and not a["drive"]["fallback"]


def _rig(*sets: str, record=None):
    """Drive (a thread) and host in this process, lockstep, the host's bus in the fault layer."""
    bench = load_bench(CONFIG, [f"bus.channel={_channel()}", *sets])
    bus = open_bus(bench, host=True)
    host = Host(bench, bus, recorder=record)   # (first, as `hil bench`: its tuner may compile for a while)
    drive, out = spawn_drive(bench, str(CONFIG), [], None)
    try:
        host.attach()
        host.start()
        run_one(host)
        summary = host.summary()
    finally:
        bus.shutdown()
        drive.join(30)
    return bench, host, out["drives"][bench["node_id"]], summary


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _applied(drive) -> list[tuple[int, int]]:
    """(gains seq, sample) of every set of gains the drive applied (its own log), in order."""
    return [(s, k) for s, k, _kp, _ki in drive.applied]


def _check_gains(bench, host, drive) -> None:
    """What the drive applied (its own log, not what the bus told the host): each set of gains
    the host sent, at most once, in the order sent (never after newer ones), exactly the values
    sent, inside the drive's bounds; the drive ends on the last it applied."""
    seqs = [s for s, *_ in drive.applied]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    (klo, khi), (ilo, ihi) = bench["drive"]["kp"], bench["drive"]["ki"]
    for s, _k, kp, ki in drive.applied:
        _end, sent_kp, sent_ki = host.result.sent[s]
        assert (kp, ki) == (_f32(sent_kp), _f32(sent_ki))
        assert klo <= kp <= khi and ilo <= ki <= ihi
    if drive.applied:
        assert drive.runner.gains.tolist() == list(drive.applied[-1][2:])


def test_repeated_and_reordered_answers_apply_at_most_once_and_never_stale():
    bench, host, drive, s = _rig("faults.host_to_drive.duplicate_rate=0.2", "faults.host_to_drive.reorder_rate=0.2",
                                 "faults.host_to_drive.reorder_window=2")
    f = s["faults"]["host_to_drive"]
    assert f["duplicated"] > 0 and f["reordered"] > 0 and s["done"]
    assert drive.counters["unpaired_gains"] + drive.counters["stale_gains"] > 0    # the drive dropped some
    _check_gains(bench, host, drive)
    # the host counts every set of gains lost on the way, and every one that took effect more
    # than a period after its window (a pair held back behind the Cycle_Done acts a period late)
    late = sum(1 for seq, k, *_g in drive.applied if k - host.result.sent[seq][0] > host.period_steps)
    assert s["unacked"] > 0 and s["deadline_misses"] == s["unacked"] + late


def test_a_host_silence_trips_the_watchdog_and_tuning_resumes_after_it():
    at, length = 1.5, 0.15
    bench, host, drive, s = _rig(f"faults.host_to_drive.silence.at_s={at}",
                                 f"faults.host_to_drive.silence.for_s={length}")
    dt, wd = bench["run"]["tuner"]["dt_s"], bench["link"]["watchdog_timeout_s"]
    assert s["faults"]["host_to_drive"]["silenced"] > 0 and s["faults"]["host_to_drive"]["lockstep_syncs"] > 0
    assert drive.fallback_step is not None and s["clear_errors_sent"] >= 1 and not drive.fallback
    # the last frame the drive heard is the answer of the last window before the silence: the
    # watchdog trips one timeout later, checked at the drive's next poll (a window or a tick)
    silent_from = max(k for s, k in _applied(drive) if host.result.sent[s][0] * dt < at)
    assert silent_from * dt + wd < drive.fallback_step * dt <= silent_from * dt + wd + 5e-3
    after = [k for _s, k in _applied(drive) if k * dt > at + length]
    assert after and min(after) * dt < at + length + 0.1     # tuning again within 100 ms of its end
    _check_gains(bench, host, drive)


def test_a_flood_that_starves_the_host_trips_the_watchdog_and_it_recovers():
    bench, host, drive, s = _rig("faults.babble.id=0", "faults.babble.rate_hz=20000", "faults.babble.at_s=1.0",
                                 "faults.babble.for_s=0.2")
    f = s["faults"]
    assert f["host_to_drive"]["starved"] > 0 and f["host_to_drive"]["babble_frames"] > 0
    assert drive.fallback_step is not None and s["clear_errors_sent"] >= 1 and not drive.fallback
    dt = bench["run"]["tuner"]["dt_s"]
    assert any(k * dt > 1.2 for _s, k in _applied(drive))
    _check_gains(bench, host, drive)


# ------------------------------------------------------------------------------------------ property

RATES = st.sampled_from([0.0, 0.0, 0.01, 0.05, 0.2])


@settings(max_examples=10, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@example(d2h=(0.2, 0.0, 0.0, 0.0, "crc"), h2d=(0.0, 0.0, 0.0, 0.0, "crc"), jitter=0.0, seed=484)  # end heartbeats lost
@example(d2h=(0.01, 0.2, 0.05, 0.2, "deliver"), h2d=(0.0, 0.0, 0.05, 0.2, "deliver"), jitter=1e-3, seed=286)
@given(d2h=st.tuples(RATES, RATES, RATES, RATES, st.sampled_from(["crc", "deliver"])),
       h2d=st.tuples(RATES, RATES, RATES, RATES, st.sampled_from(["crc", "deliver"])),
       jitter=st.sampled_from([0.0, 1e-3, 4e-3]), seed=st.integers(0, 1000))
def test_no_fault_crashes_the_drive_or_applies_a_bad_or_stale_gain(d2h, h2d, jitter, seed):
    sets = ["scenario.duration_s=0.25", f"run.seed={seed}", f"faults.host_to_drive.jitter_s={jitter}"]
    for name, (drop, dup, reorder, corrupt, mode) in (("drive_to_host", d2h), ("host_to_drive", h2d)):
        sets += [f"faults.{name}.drop_rate={drop}", f"faults.{name}.duplicate_rate={dup}",
                 f"faults.{name}.reorder_rate={reorder}", f"faults.{name}.corrupt_rate={corrupt}",
                 f"faults.{name}.corrupt_mode={mode}"]
    bench, host, drive, s = _rig(*sets)
    assert s["done"] and drive.runner.k == drive.runner.n_steps          # the run completed
    _check_gains(bench, host, drive)
    # every frame is accounted for: each frame offered to the layer was lost, or delivered (twice
    # when repeated; a lost Cycle_Done as its Lockstep_Sync), or is still held back; the exempt
    # ones (the lockstep handshake, the host's heartbeat in lockstep) passed untouched
    fb = s.get("faults")
    if fb:
        for d in ("drive_to_host", "host_to_drive"):
            c = fb[d]
            lost = sum(c.get(k, 0) for k in ("dropped", "silenced", "starved", "corrupted_crc"))
            assert c.get("offered", 0) - lost + c.get("duplicated", 0) + c.get("lockstep_syncs", 0) == \
                c.get("delivered", 0) + c["held"], (d, c)
        # the host read what the layer delivered of the drive's frames (less what waits unread)
        link, bus = host.link.counters, host.link.bus
        unread = len(bus._ready)
        passed = sum(fb["drive_to_host"].get(k, 0) for k in ("delivered", "handshake")) + \
            host.link.bus.counts["drive_to_host"]["before_start"]
        assert link["rx"] + link["ignored"] + link["rejected"] == passed - unread


# ------------------------------------------------------------------------------------------ record

def test_a_recorded_fault_run_audits_ok_because_its_faults_are_in_the_record(tmp_path):
    """Lost answers in the record: the audit explains each unacknowledged set of gains by the
    recorded fault that hit it, and reports the same record without its /faults channel as wrong."""
    from hil.record.audit import audit
    from hil.record.reader import read_log
    from hil.record.replay import replay

    path = tmp_path / "faults.mcap"
    args = [str(BIN / "hil"), "bench", "--config", str(CONFIG), "--spawn-drive", "--json", "--record", str(path),
            "--set", f"bus.channel={_channel()}", "--set", "faults.host_to_drive.drop_rate=0.02",
            "--set", "faults.drive_to_host.drop_rate=0.01"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    log = read_log(path)
    events = log.topic("/faults")
    injected = out["faults"]["host_to_drive"]["dropped"] + out["faults"]["drive_to_host"]["dropped"]
    assert len(events) == injected > 0 and {e["kind"] for e in events} == {"dropped"}
    a = audit(log)
    assert a["ok"], a["problems"]
    assert a["unacked"] == out["unacked"] == a["unacked_by_injected_faults"] > 0
    assert a["injected"] == {"dropped": injected}
    assert replay(log)["mismatches"] == 0
    from hil.report.plots import report

    rep = report(log, tmp_path / "report")
    assert "speed.png" in rep["files"]
    assert f'"dropped": {out["faults"]["host_to_drive"]["dropped"]}' in (tmp_path / "report/summary.md").read_text()
    log.messages.pop("/faults")
    b = audit(log)
    assert not b["ok"] and b["problem_count"] == out["unacked"]
    assert len(b["problems"]) == 1 and f"(and {out['unacked'] - 1} more like it)" in b["problems"][0]   # one line


def test_a_passive_log_without_directions_audits_frames_by_id(tmp_path):
    """python-can's own can.Logger writes no direction: Set_Vel_Gains is still a gains frame (never
    'unknown'), and the unacknowledged ones make one finding with its count."""
    from hil.record.audit import audit
    from hil.record.reader import read_log

    path = tmp_path / "passive.mcap"
    with can.Logger(str(path)) as logger:
        for i in range(50):
            logger.on_message_received(can.Message(arbitration_id=0x1B, data=struct.pack("<ff", 1.0 + i, 2.0),
                                                   is_extended_id=False, timestamp=float(i)))
    a = audit(read_log(path))
    assert a["frames"] == 50 and a["problem_count"] == 50 and not any("unknown" in p for p in a["problems"])
    assert a["problems"] == ["gains seq 0 (tx frame 0) never acknowledged (and 49 more like it)"]
