"""Helpers several test modules share: processes in this session's network namespace, and
copying an MCAP record with some of its messages edited (a record someone tampered with)."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

from mcap.writer import Writer

from hil.record.reader import read_log
from hil.record.schemas import CHANNELS

ROOT = Path(__file__).resolve().parents[1]
NETNS = ROOT / "scripts" / "netns-bus.sh"
HANG_S = 300.0      # a guard against a hung process, never a speed check


def netns_cmd(netns: str, *args: str) -> list[str]:
    return [str(NETNS), "exec", netns, *args]


def netns_run(netns: str, *args: str, timeout: float = HANG_S) -> subprocess.CompletedProcess:
    return subprocess.run(netns_cmd(netns, *args), capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def netns_popen(netns: str, *args: str) -> subprocess.Popen:
    # `ip netns exec` execs the command: the child's pid is the command's, signals reach it
    return subprocess.Popen(netns_cmd(netns, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT)


def wait_for_line(path: Path, needle: str, timeout: float = HANG_S) -> str:
    """The first line of the file at path that contains needle, once it is there."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists():
            for line in path.read_text().splitlines():
                if needle in line:
                    return line
        time.sleep(0.02)
    raise AssertionError(f"no {needle!r} in {path} within {timeout} s:\n{path.read_text() if path.exists() else ''}")


def stop(*procs: subprocess.Popen) -> None:
    """Kill what still runs and reap everything."""
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.communicate(timeout=HANG_S)


def rewrite_record(src: Path, dst: Path, edit) -> None:
    """Copy a record message by message; edit(topic, obj) returns the object to write or None to drop it."""
    log = read_log(src)
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start()
        ch = {}
        for topic, schema in CHANNELS.items():
            sid = w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            ch[topic] = w.register_channel(topic, "json", sid)
        for topic, items in log.messages.items():
            for t, seq, obj in items:
                obj = edit(topic, obj)
                if obj is not None:
                    w.add_message(ch[topic], log_time=t, data=json.dumps(obj).encode(), publish_time=t, sequence=seq)
        w.finish()


def kill_mid_run(log: Path, drive: subprocess.Popen, host: subprocess.Popen, victim: str,
                 after_s: float) -> tuple[str, str]:
    """Once the drive logs its start, let the run go on for after_s (s), SIGKILL the victim
    ("host" or "drive") and return the survivor's (stdout, stderr) when it ends."""
    killed, survivor = (host, drive) if victim == "host" else (drive, host)
    try:
        wait_for_line(log, "start: real-time")
        time.sleep(after_s)
        killed.send_signal(signal.SIGKILL)
        return survivor.communicate(timeout=HANG_S)
    finally:
        stop(host, drive)
