"""link.host_allowance_s auto: the host that measures itself (hil.host.allowance), the drive that
takes its windows earlier on the host's word (Bench_Host Host_Allowance), and the record that
replays with the allowance each cycle ran on.

The drive's part runs on the deterministic rig of tests/test_realtime_protocol.py (the real drive's
real-time loop, the real host served in the drive's receive path): the allowance frame is sent at
a known sample, so every outcome is a function of samples, never of the wall clock.
"""

from __future__ import annotations

import json
import logging

import pytest
from helpers import rewrite_record
from test_realtime_protocol import Rig, _bench
from test_record import BENCH

from hil.cli import main
from hil.config import ConfigError, load_bench
from hil.host.allowance import CHECK_EVERY, EARLY_CHECK_EVERY, RESEND_EVERY, START_FACTOR, AutoAllowance, needed_s
from hil.protocol import codec as P
from hil.protocol.budget import answer_latency_steps
from hil.protocol.schedule import capture_sample
from hil.record.reader import read_log
from hil.record.replay import replay
from hil.tuner.catscg import Catscg

RAISED_S = 2.0e-3


def test_auto_is_for_real_time_and_a_bad_value_names_the_field():
    rt = load_bench(BENCH, ["time_mode=realtime", "link.host_allowance_s=auto"])
    assert rt["link"]["host_allowance_auto"] is True and rt["link"]["host_allowance_s"] > 0
    assert load_bench(BENCH, [])["link"]["host_allowance_auto"] is False
    with pytest.raises(ConfigError, match=r"link\.host_allowance_s: auto is for time_mode realtime"):
        load_bench(BENCH, ["link.host_allowance_s=auto"])   # (lockstep)
    with pytest.raises(ConfigError, match=r"link\.host_allowance_s: must be a number >= 0 \(s\) or auto"):
        load_bench(BENCH, ["time_mode=realtime", "link.host_allowance_s=fast"])


def test_the_allowance_rises_with_the_answers_p99_never_falls_and_stops_at_the_slack(caplog):
    bench = load_bench(BENCH, ["time_mode=realtime", "link.host_allowance_s=auto"])
    a = AutoAllowance(bench["link"], bench["run"]["tuner"])
    start = a.allowance_s
    assert [a.observe(0.2e-3) for _ in range(CHECK_EVERY)] == [None] * CHECK_EVERY   # needs less: kept
    assert a.allowance_s == start
    early = AutoAllowance(bench["link"], bench["run"]["tuner"])   # slow first answers: raised at the 10th
    sent = [early.observe(1.2e-3) for _ in range(EARLY_CHECK_EVERY)]
    assert sent[:-1] == [None] * (EARLY_CHECK_EVERY - 1) and sent[-1] == pytest.approx(needed_s(1.2e-3))
    sent = [a.observe(1.2e-3) for _ in range(2 * CHECK_EVERY)]
    raised = [s for s in sent if s is not None]
    assert raised and raised[-1] == a.allowance_s == pytest.approx(needed_s(1.2e-3)) and a.raises >= 1
    assert a.allowance_s > start
    high = a.allowance_s
    repeats = [a.observe(0.1e-3) for _ in range(RESEND_EVERY)]   # faster now: never lowered, repeated once
    assert a.allowance_s == high and [s for s in repeats if s is not None] == [high]
    with caplog.at_level(logging.WARNING, logger="hil"):
        for _ in range(3 * CHECK_EVERY):
            a.observe(1.0)   # a second per answer: more than any period has
    assert a.allowance_s == a.max_s and a.capped
    assert "the period's slack allows" in caplog.text
    # the slack: what the period leaves after the window's and the answer's bus time
    tuner = bench["run"]["tuner"]
    window = round(tuner["window_s"] / tuner["dt_s"]) + 1
    steps = answer_latency_steps({**bench["link"], "host_allowance_s": a.max_s}, window, tuner["dt_s"])
    assert steps < round(tuner["period_s"] / tuner["dt_s"])


def test_the_start_value_comes_from_synthetic_cycles_and_leaves_the_tuner_as_it_was():
    bench = load_bench(BENCH, ["time_mode=realtime", "link.host_allowance_s=auto"])
    run = bench["run"]
    tuner = Catscg(run["motor"], run["tuner"], run["seed"])
    memory = (tuner.state.snapshot(), tuner.theta.tolist(), tuner.gains.tolist())
    a = AutoAllowance(bench["link"], run["tuner"])
    v = a.measure(tuner)
    assert v == a.start_s == a.allowance_s == min(needed_s(START_FACTOR * a.synthetic_p99_us * 1e-6), a.max_s)
    assert a.synthetic_p99_us > 0
    assert (tuner.state.snapshot(), tuner.theta.tolist(), tuner.gains.tolist()) == memory


def _rig_with_allowance_at(window: int, allowance_s: float, mode: str = "realtime") -> Rig:
    """A rig whose host tells the drive allowance_s once the drive has taken `window` windows."""
    sets = ["link.host_allowance_s=auto"] if mode == "realtime" else []
    bench = _bench(mode, *sets)
    told = []

    def tick(k):
        if not told and rig.drive.window_seq >= window:
            told.append(k)
            if mode == "realtime":
                rig.host._use_allowance(allowance_s)
            else:
                rig.host.link.send("Bench_Host", {"Host_Mux": P.HOST_ALLOWANCE, "Host_Allowance": allowance_s})

    rig = Rig(bench, plan=lambda i: 0, on_tick=tick)
    rig.host.allowance = None   # (its own timing would raise it too: here only the test's word counts)
    rig.told = told
    return rig


def test_the_drive_takes_the_later_windows_earlier_by_the_host_allowance_and_the_gains_stay_on_time():
    rig = _rig_with_allowance_at(20, RAISED_S)
    before = rig.host.latency_steps
    s = rig.run()
    d, h = rig.drive, rig.host
    link = d.link
    after = answer_latency_steps(link, d.n_w + 1, d.dt)
    assert link["host_allowance_s"] == RAISED_S and d.latency_steps == h.latency_steps == after > before
    assert s["host_allowance_s"] == RAISED_S and s["allowance_updates"] == 1 and s["rejected"] == 0
    # the schedule with the latency changed from window m on (hil.protocol.schedule's rule)
    def schedule(m):
        out, previous = [], d.instants[0]
        for i, k in enumerate(d.instants):
            lat = before if i < m else after
            capture = capture_sample(k, previous, lat, True)
            previous = capture + lat
            out.append((capture, previous))
        return out

    ends = rig.ends()
    m = next(m for m in (20, 21) if [c for c, _e in schedule(m)] == [ends[i] for i in range(len(d.instants))])
    for i, (_capture, effect) in enumerate(schedule(m)):
        assert rig.effects()[i] == (P.ACK_APPLIED, effect)   # every gains set at its effect sample
    assert schedule(m)[-1][1] == d.instants[-1]              # (in steady rhythm: the tuning instant)
    summary = h.summary()
    assert summary["late_effects"] == 0 and summary["deadline_misses"] == 0
    assert h.tuner.n_lead == round(after * d.dt / h.tuner.pred_dt)


def test_an_allowance_past_the_period_is_rejected_and_lockstep_ignores_the_frame():
    rig = _rig_with_allowance_at(5, 60e-3)   # 60 ms: the latency would pass the 5 ms period
    s = rig.run()
    assert s["rejected"] == 1 and s["allowance_updates"] == 0 and rig.drive.latency_steps < rig.drive.period_steps
    lock = _rig_with_allowance_at(5, RAISED_S, mode="lockstep")
    steps = lock.drive.latency_steps
    ls = lock.run()
    assert lock.told and ls["ignored"] >= 1 and ls["allowance_updates"] == 0 and lock.drive.latency_steps == steps
    assert [e for _i, (_r, e) in sorted(lock.effects().items())] == [e for _c, e in lock.drive.schedule]


def test_a_bench_on_auto_reports_its_allowance_and_its_record_replays_with_each_cycles(tmp_path, capsys):
    path = tmp_path / "auto.mcap"
    assert main(["bench", "--config", BENCH, "--spawn-drive", "--set", "time_mode=realtime", "--set",
                 "link.host_allowance_s=auto", "--set", "link.latency_compensation=always",
                 "--record", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ha = out["host_allowance"]
    assert ha["mode"] == "auto" and 0 < ha["start_s"] <= ha["end_s"] <= ha["max_s"]
    # the drive took the host's word (a raise sent after the drive's last window may miss it)
    assert ha["start_s"] - 1e-6 <= out["drive"]["host_allowance_s"] <= ha["end_s"] + 1e-6   # (the frame's 1 us)
    assert out["drive"]["allowance_updates"] >= 1
    log = read_log(path)
    cycles = log.topic("/tuner/cycles")
    allowances = [c["allowance_us"] * 1e-6 for c in cycles]
    assert allowances == sorted(allowances) and allowances[0] == pytest.approx(ha["start_s"])
    assert allowances[-1] == pytest.approx(ha["end_s"])
    r = replay(log)
    assert r["cycles"] == len(cycles) >= 590 and r["mismatches"] == 0
    # the same record with every cycle's allowance said to be 2.5 ms: the lead is wrong, decisions differ
    edited = tmp_path / "edited.mcap"
    rewrite_record(path, edited, lambda topic, obj: dict(obj, allowance_us=2500.0) if topic == "/tuner/cycles" else obj)
    assert replay(read_log(edited))["mismatches"] > 0
