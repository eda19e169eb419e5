"""The kernel's packet loss on the netns bus against the bench's own fault layer, same loss rate.

Lockstep over python-can's udp_multicast in a network namespace this script creates with
scripts/netns-bus.sh and deletes at the end (needs root and iproute2's `ip netns`): for seeds
1..N, `hil bench --config configs/bench/lockstep-netns.yaml --spawn-drive --json` (drive and host
as two processes) under
  fault_free        nothing injected
  layer             the fault layer (hil/bus/faults.py) dropping LOSS % of the frames each way
                    (faults.drive_to_host.drop_rate and faults.host_to_drive.drop_rate): a
                    kernel loss on lo hits both directions too
  kernel            LOSS % of the packets on the namespace's lo lost by the kernel: tc netem
                    (`scripts/netns-bus.sh netem NAME loss LOSS%`) where the kernel has it, else
                    nftables' random drop (`scripts/netns-bus.sh loss NAME LOSS`); no fault layer,
                    so the drive does not announce its waits (no Lockstep_Await)
  kernel_announced  the same kernel loss with an inert fault layer (faults.host_to_drive.delay_s
                    = 1e-9 s: zero samples), which makes the lockstep drive announce each wait so
                    the host answers the windows it lost
The kernel knows nothing of the lockstep handshake: a lost answer (or the end of a window the
host never learns of) leaves the drive waiting for link.answer_timeout_s of wall time, then in
fallback until the host's Clear_Errors; those stalls are counted from the drive's log.

  python benchmarks/bench_netem.py                 # 1 % loss, seeds 1..3 (a few minutes)
  python benchmarks/bench_netem.py --loss 5 --seeds 2 --set link.answer_timeout_s=0.5

Prints ONE JSON object: machine, the kernel's loss backend and why netem is not it where so,
per run: rc, done, wall_s, ise, ise_after_startup, frames lost (the host's window assembler),
incomplete_windows, unacked, deadline_misses, clear_errors_sent, the fault layer's injected
counts, the kernel's dropped packets, the drive's answer-timeout stalls, unpaired gains and
rejected frames; and per condition the means. A progress line per run on stderr. One process
pair at a time (two processes). Exit 0 when every run completed, 1 when one did not, 2 without
root or `ip netns`.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hil.sysinfo import machine, netns_problem

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
NETNS = ROOT / "scripts" / "netns-bus.sh"
CONFIG = "configs/bench/lockstep-netns.yaml"
HANG_S = 900.0     # a guard per run, never a speed check



def sh(*args: str, check: bool = False) -> subprocess.CompletedProcess:
    return subprocess.run([str(NETNS), *args], capture_output=True, text=True, check=check)


def kernel_drops(ns: str) -> int:
    """Packets the kernel dropped so far in the namespace: netem's qdisc or the nft counter."""
    out = sh("stats", ns).stdout
    n = sum(int(m) for m in re.findall(r"\(dropped (\d+),", out))
    n += sum(int(m) for m in re.findall(r"counter packets (\d+) bytes \d+ drop", out))
    return n


def set_kernel_loss(ns: str, backend: str, pct: float | None) -> None:
    if backend == "netem":
        sh("netem", ns, *(["off"] if pct is None else ["loss", f"{pct}%"]), check=True)
    else:
        sh("loss", ns, "off" if pct is None else str(pct), check=True)


def pick_backend(ns: str) -> tuple[str | None, str | None]:
    """netem where the kernel has it, else nft; (backend, why not netem)."""
    r = sh("netem", ns, "loss", "1%")
    sh("netem", ns, "off")
    if r.returncode == 0:
        return "netem", None
    why = r.stderr.strip()
    r2 = sh("loss", ns, "1")
    sh("loss", ns, "off")
    if r2.returncode == 0:
        return "nft", why
    return None, f"{why}; {r2.stderr.strip()}"


def one_run(ns: str, seed: int, sets: list[str]) -> dict:
    log = Path(tempfile.mkstemp(prefix="bench-netem-drive-", suffix=".log")[1])
    cmd = [str(NETNS), "exec", ns, str(BIN / "hil"), "bench", "--config", CONFIG, "--spawn-drive", "--json",
           "--seed", str(seed), "--drive-log", str(log)]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=HANG_S)
        rc, out, err = r.returncode, r.stdout, r.stderr
    except subprocess.TimeoutExpired as e:
        rc, out, err = None, e.stdout or "", f"hung: killed after {HANG_S} s"
    run = {"seed": seed, "rc": rc, "wall_s": round(time.monotonic() - t0, 2)}
    text = log.read_text() if log.exists() else ""
    log.unlink(missing_ok=True)
    run["drive_answer_timeouts"] = len(re.findall(r"no answer to window \d+ within", text))
    try:
        b = json.loads(out.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError, AttributeError):
        run["error"] = (err or "")[-1500:]
        return run
    d = b.get("drive") or {}
    run.update(done=b.get("done"), ise=b.get("ise"), ise_after_startup=b.get("ise_after_startup"),
               frames_lost=b["frames"]["lost"], incomplete_windows=b.get("incomplete_windows"),
               cycles=b.get("cycles"), unacked=b.get("unacked"), deadline_misses=b.get("deadline_misses"),
               clear_errors_sent=b.get("clear_errors_sent"), drive_fallback_at_end=d.get("fallback"),
               drive_unpaired_gains=d.get("unpaired_gains"), drive_rejected=d.get("rejected"),
               drive_deadline_misses=d.get("deadline_misses"),
               injected={f"{k}.{kind}": v for k, c in (b.get("faults") or {}).items() if isinstance(c, dict)
                         for kind, v in c.items() if kind not in ("offered", "delivered", "held") and v})
    return run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--loss", type=float, default=1.0, help="loss in %% of frames / packets (default 1)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 1..N per condition (default 3)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="passed to every hil bench run (repeatable)")
    args = p.parse_args(argv)
    why = netns_problem()
    if why:
        print(f"bench_netem: {why}", file=sys.stderr)
        return 2
    ns = f"hilnetem{os.getpid()}"
    sh("up", ns, check=True)
    runs: dict[str, list[dict]] = {}
    try:
        backend, not_netem = pick_backend(ns)
        if backend is None:
            print(f"bench_netem: no kernel loss here: {not_netem}", file=sys.stderr)
            return 2
        rate = args.loss / 100.0
        conditions = {
            "fault_free": (None, []),
            "layer": (None, [f"faults.drive_to_host.drop_rate={rate}", f"faults.host_to_drive.drop_rate={rate}"]),
            "kernel": (args.loss, []),
            "kernel_announced": (args.loss, ["faults.host_to_drive.delay_s=1e-9"]),
        }
        total = len(conditions) * args.seeds
        i = 0
        for name, (pct, sets) in conditions.items():
            runs[name] = []
            for seed in range(1, args.seeds + 1):
                set_kernel_loss(ns, backend, pct)
                before = kernel_drops(ns)
                r = one_run(ns, seed, list(args.sets) + sets)
                r["kernel_dropped"] = kernel_drops(ns) - before
                set_kernel_loss(ns, backend, None)
                runs[name].append(r)
                i += 1
                print(f"[{i}/{total}] {name} seed {seed}: rc {r['rc']} ISE {r.get('ise')} lost {r.get('frames_lost')} "
                      f"incomplete {r.get('incomplete_windows')} stalls {r['drive_answer_timeouts']} "
                      f"kernel dropped {r['kernel_dropped']} {r['wall_s']} s", file=sys.stderr, flush=True)
    finally:
        sh("down", ns)

    def mean(xs):
        xs = [x for x in xs if x is not None]
        return sum(xs) / len(xs) if xs else None

    keys = ("ise", "ise_after_startup", "frames_lost", "incomplete_windows", "cycles", "unacked", "deadline_misses",
            "clear_errors_sent", "drive_answer_timeouts", "kernel_dropped", "drive_unpaired_gains", "drive_rejected",
            "wall_s")
    summary = {}
    for name, rs in runs.items():
        s = {"n": len(rs), "completed": sum(1 for r in rs if r["rc"] == 0 and r.get("done"))}
        s.update({k: mean([r.get(k) for r in rs]) for k in keys})
        inj: dict = {}
        for r in rs:
            for k, v in (r.get("injected") or {}).items():
                inj[k] = inj.get(k, 0) + v / len(rs)
        s["injected_mean"] = inj
        summary[name] = s
    out = {"benchmark": "bench_netem", "machine": machine(), "config": CONFIG, "sets": args.sets,
           "loss_pct": args.loss, "seeds": args.seeds, "kernel_backend": backend, "why_not_netem": not_netem,
           "answer_timeout_s_note": "a lost answer stalls the lockstep drive link.answer_timeout_s (wall)",
           "summary": summary, "runs": runs}
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0 if all(s["completed"] == s["n"] for s in summary.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
