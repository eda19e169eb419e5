"""JSON schemas of the record's channels, so Foxglove and plain MCAP readers open the file.

/can/frames mirrors ROS 2's can_msgs/Frame (id, is_rtr, is_extended, is_error, dlc, data) and
adds direction, bus channel, is_fd, the bus timestamp and a per-direction counter. Numeric arrays
(windows, truth traces) are objects {dtype, shape, base64}: the exact float64 bytes, which cost a
tenth of a JSON number list to write and keep replay bit-exact.
"""

import base64
import re
from pathlib import Path

PROTOCOL_DIR = Path(__file__).resolve().parents[1] / "protocol"   # the DBCs (hil.protocol)

ARRAY = {
    "type": "object",
    "description": "numeric array: little-endian float64, row-major",
    "properties": {
        "dtype": {"type": "string", "enum": ["<f8"]},
        "shape": {"type": "array", "items": {"type": "integer"}},
        "base64": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["dtype", "shape", "base64"],
}


def pack_bytes(raw: bytes, shape) -> dict:
    """The ARRAY record of raw little-endian float64 bytes of the given shape (no numpy needed:
    the writer process does not import it)."""
    return {"dtype": "<f8", "shape": list(shape), "base64": base64.b64encode(raw).decode("ascii")}


def array_bytes(a) -> tuple[bytes, tuple]:
    """(raw little-endian float64 bytes, shape) of a, for pack_bytes."""
    import numpy as np

    a = np.ascontiguousarray(a, dtype="<f8")
    return a.tobytes(), a.shape


def pack_array(a) -> dict:
    """The ARRAY record of a (any shape, cast to float64)."""
    return pack_bytes(*array_bytes(a))


def unpack_array(obj):
    """The numpy array of an ARRAY record."""
    import numpy as np

    if not isinstance(obj, dict) or obj.get("dtype") != "<f8":
        raise ValueError(f"not a packed float64 array: {str(obj)[:80]}")
    return np.frombuffer(base64.b64decode(obj["base64"]), dtype="<f8").reshape(obj["shape"])

CAN_FRAME = {
    "title": "hil.CanFrame",
    "type": "object",
    "properties": {
        "timestamp": {"type": "number", "description": "bus timestamp (s)"},
        "id": {"type": "integer"}, "is_rtr": {"type": "boolean"}, "is_extended": {"type": "boolean"},
        "is_error": {"type": "boolean"}, "is_fd": {"type": "boolean"}, "dlc": {"type": "integer"},
        "data": {"type": "array", "items": {"type": "integer"}},
        "direction": {"type": "string", "enum": ["tx", "rx"]},
        "channel": {"type": "string"},
        "counter": {"type": "integer", "description": "per-direction frame counter, contiguous from 0"},
    },
    "required": ["timestamp", "id", "is_extended", "dlc", "data", "direction", "counter"],
}

def dbc_signal_names(directory: Path = PROTOCOL_DIR) -> list[str]:
    """Every signal name of the project's DBCs, sorted: their ` SG_ name [mux] : ...` lines, read
    as text (the writer process does not load cantools; tests/test_record_schemas.py checks the
    names against cantools)."""
    return sorted({n for p in directory.glob("*.dbc")
                   for n in re.findall(r"^\s*SG_\s+(\w+)", p.read_text(), flags=re.MULTILINE)})


SIGNALS = {
    "title": "hil.Signals",
    "type": "object",
    "description": "a frame of the recorder's node decoded with drive.dbc: its signals as numbers",
    "properties": {
        "message": {"type": "string"}, "node": {"type": "integer"}, "direction": {"type": "string"},
        "signals": {"type": "object", "properties": {n: {"type": "number"} for n in dbc_signal_names()},
                    "additionalProperties": False},
        "nonfinite": {"type": "array", "items": {"type": "string"},
                      "description": "signals whose value was NaN or infinite (left out of signals)"},
    },
    "required": ["message", "node", "direction", "signals"],
}

# Theta by name, per motor model (hil.models.bldc / dc THETA_NAMES, "/" as "_", "1/" as "inv_"),
# keyed by the length of Theta (7 BLDC, 6 DC)
THETA_FIELDS = {7: ("b0_J", "km_J", "ke_L", "R_L", "inv_L", "inv_J", "tau_L"),
                6: ("Ra_La", "K_La", "inv_La", "Bm_J", "K_J", "TL_J")}
NUMBERS = {"type": "array", "items": {"type": "number"}}

TUNER_CYCLE = {
    "title": "hil.TunerCycle",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "description": "sample of the tuning instant"},
        "t": {"type": "number", "description": "time of the tuning instant (s)"},
        "window_seq": {"type": "integer", "description": "the capture window's number (bench runs)"},
        "gains_seq": {"type": "integer", "description": "the number the gains went out with (bench runs)"},
        "node": {"type": "integer", "description": "node id of the axis whose tuner decided; absent "
                 "(in-process runs, records from before several axes): the config's node_id"},
        "kp": {"type": "number", "description": "gains out (V s/rad)"},
        "ki": {"type": "number", "description": "V/rad"},
        "kp_before": {"type": "number", "description": "gains in force at the tuning instant (V s/rad)"},
        "ki_before": {"type": "number", "description": "V/rad"},
        "cycle_us": {"type": "number", "description": "identification + prediction time (us)"},
        "allowance_us": {"type": "number", "description": "the host's allowance for a cycle (us; bench runs)"},
        "answer_us": {"type": "number", "description": "the host's answer: the window's last frame in to the "
                                                       "gains out (us; bench runs)"},
        "kept": {"type": "boolean", "description": "the gains in force were kept (keep_margin)"},
        "transient": {"type": "boolean", "description": "the prediction ran over transient_horizon_s"},
        "theta_by_name": {"type": "object", "description": "identified Theta by name (BLDC or DC model)",
                          "properties": {n: {"type": "number"} for names in THETA_FIELDS.values() for n in names}},
        "states": {**ARRAY, "description": "window (n+1) x [theta rad, w rad/s, ia A, ib A, integral rad] "
                   "(dc: [ia A, w rad/s, integral rad]), float64"},
        "u": {**ARRAY, "description": "voltage over each window step (V), float64"},
        "state_before": {"type": "object", "description": "generator states at entry, for replay",
                         "properties": {"rng": {"type": "string", "description": "uint64, decimal (exceeds 2^53)"},
                                        "lozi": NUMBERS}},
        "theta_before": NUMBERS, "gains_before": {**NUMBERS, "description": "[kp V s/rad, ki V/rad]"},
        "theta": {**NUMBERS, "description": "identified Theta (exact)"},
        "id_cost": {"type": "number", "description": "absent when not finite"},
        "gains": {**NUMBERS, "description": "[kp V s/rad, ki V/rad] (exact)"},
        "pred_cost": {"type": "number", "description": "rad^2 s; absent when not finite"},
        "pred_violations": {"type": "number"}, "evaluations": {"type": "integer"},
        "id_us": {"type": "number"}, "pred_us": {"type": "number"},
        "extra": {"type": "object", "description": "the tuner's reasons, where its options are on",
                  "properties": {
                      "proposed": {**NUMBERS, "description": "the optimiser's gains before gain_move_fraction"},
                      "current_cost": {"type": "number", "description": "rad^2 s: the gains in force, predicted"},
                      "current_violations": {"type": "number"}, "kept": {"type": "boolean"},
                      "transient": {"type": "boolean"}}},
    },
    "required": ["step", "kp", "ki", "kp_before", "ki_before", "cycle_us", "kept", "transient", "states", "u",
                 "state_before", "theta_before", "gains_before", "theta", "gains"],
}

CONFIG = {"title": "hil.Config", "type": "object", "description": "the resolved config of the run",
          "properties": {"json": {"type": "string", "description": "the config, as JSON text"}},
          "required": ["json"]}
# the summary's figures a plot or a table wants, beside the whole summary as JSON text
SUMMARY_SCALARS = {"done": "boolean", "ise": "number", "cycles": "integer", "windows": "integer",
                   "deadline_misses": "integer", "late_effects": "integer", "sim_s": "number", "wall_s": "number"}
SUMMARY = {"title": "hil.Summary", "type": "object", "description": "the run's summary, as printed by --json",
           "properties": {"json": {"type": "string", "description": "the summary, as JSON text"},
                          **{k: {"type": t} for k, t in SUMMARY_SCALARS.items()}},
           "required": ["json"]}
PLANT_TRACE = {
    "title": "hil.PlantTrace",
    "type": "object",
    "description": "the emulator's truth: in-process runs at full rate over short windows; the drive's "
                   "record (firmware-sim --record) decimated, with node and t (s) as its first columns",
    "properties": {"t": {"type": "number", "description": "start of the span (s); -1 for the overview"},
                   "columns": {"type": "array", "items": {"type": "string"}},
                   "rows": {**ARRAY, "description": "rows x columns, float64"}},
}

FAULT = {
    "title": "hil.Fault",
    "type": "object",
    "description": "a fault the bench's fault layer injected (hil.bus.faults)",
    "properties": {"t": {"type": "number", "description": "time of the run (s): simulated in lockstep"},
                   "direction": {"type": "string", "enum": ["drive_to_host", "host_to_drive"]},
                   "kind": {"type": "string", "description": "dropped, silenced, starved, corrupted_crc, "
                            "corrupted_delivered, duplicated, reordered, delayed"},
                   "id": {"type": "integer", "description": "arbitration id of the frame"},
                   "data": {"type": "string", "description": "its data bytes (hex), as sent"}},
}

DRIVE_GAINS = {
    "title": "hil.DriveGains",
    "type": "object",
    "description": "the drive's record: a gains decision (firmware_sim.gains), at the drive's sample",
    "properties": {"node": {"type": "integer"}, "seq": {"type": "integer", "description": "the gains' number"},
                   "result": {"type": "integer", "description": "the Gains_Ack code: 0 applied"},
                   "outcome": {"type": "string"}, "sample": {"type": "integer"},
                   "t": {"type": "number", "description": "simulated time (s)"},
                   "kp": {"type": "number"}, "ki": {"type": "number"}},
}

DRIVE_SECURITY = {
    "title": "hil.DriveSecurity",
    "type": "object",
    "description": "the drive's record (security.mode cmac): the verdict on an authenticated frame, at the drive's "
                   "sample (firmware_sim.security)",
    "properties": {"node": {"type": "integer"},
                   "verdict": {"type": "string", "enum": ["verified", "mac_fail", "freshness_fail", "malformed",
                                                          "unpaired"]},
                   "id": {"type": "integer", "description": "arbitration id of the frame judged (a pair's data frame)"},
                   "data": {"type": "string", "description": "its data bytes (hex)"},
                   "auth": {"type": "string", "description": "the Gains_Auth it verified with or failed (hex)"},
                   "epoch": {"type": "integer", "description": "verified: the freshness value's epoch"},
                   "counter": {"type": "integer", "description": "verified: the freshness value's counter"},
                   "why": {"type": "string"}, "sample": {"type": "integer"},
                   "t": {"type": "number", "description": "simulated time (s)"}},
}

DRIVE_EVENT = {
    "title": "hil.DriveEvent",
    "type": "object",
    "description": "the drive's record: a watchdog fallback or its clearing, or the intrusion alarm (security.mode "
                   "cmac), at the drive's sample",
    "properties": {"node": {"type": "integer"},
                   "kind": {"type": "string", "enum": ["fallback", "cleared", "intrusion_alarm"]},
                   "sample": {"type": "integer"}, "t": {"type": "number", "description": "simulated time (s)"},
                   "why": {"type": "string"}, "kp": {"type": "number"}, "ki": {"type": "number"}},
}

TRUTH_FIELDS = ("t", "w", "ref", "err", "ia", "ib", "u", "kp", "ki")   # /plant/truth, in the writer's row order
PLANT_TRUTH = {
    "title": "hil.PlantTruth",
    "type": "object",
    "description": "the plant's truth, one decimated sample (plant.truth_hz, 1 kHz by default); its log "
                   "time is the run's start plus t, on the frames' time axis",
    "properties": {"t": {"type": "number", "description": "simulated time (s)"},
                   "node": {"type": "integer", "description": "the axis (bench runs)"},
                   "w": {"type": "number", "description": "speed (rad/s)"},
                   "ref": {"type": "number", "description": "reference speed (rad/s)"},
                   "err": {"type": "number", "description": "speed error ref - w (rad/s)"},
                   "ia": {"type": "number", "description": "A"}, "ib": {"type": "number", "description": "A"},
                   "u": {"type": "number", "description": "voltage command (V)"},
                   "kp": {"type": "number", "description": "gains in force (V s/rad)"},
                   "ki": {"type": "number", "description": "V/rad"}},
    "required": ["t", "w", "ref", "err", "u", "kp", "ki"],
}

BUS_LOAD = {
    "title": "hil.BusLoad",
    "type": "object",
    "description": "the bus load the recorder saw over each window of bus time (hil.record.busload)",
    "properties": {"t": {"type": "number", "description": "window start, bus time (s)"},
                   "window_s": {"type": "number", "description": "s"},
                   "load_pct": {"type": "number", "description": "busy share of the window, worst-case "
                                "stuffing (%)"},
                   "frames_tx": {"type": "integer"}, "frames_rx": {"type": "integer"}},
    "required": ["t", "window_s", "load_pct", "frames_tx", "frames_rx"],
}

# foxglove.Log (foxglove/schemas, schemas/jsonschema/Log.json): Foxglove's Log panel reads it as is
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LOG = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time", "description": "Timestamp of log message",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": "UNKNOWN", "const": 0}] + [{"title": k.upper(), "const": v}
                                                               for k, v in LOG_LEVELS.items()]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}

CHANNELS = {
    "/can/frames": CAN_FRAME,
    "/faults": FAULT,
    "/can/signals": SIGNALS,
    "/tuner/cycles": TUNER_CYCLE,
    "/config": CONFIG,
    "/summary": SUMMARY,
    "/plant/trace": PLANT_TRACE,
    "/drive/gains": DRIVE_GAINS,
    "/drive/events": DRIVE_EVENT,
    "/drive/security": DRIVE_SECURITY,
    "/plant/truth": PLANT_TRUTH,
    "/bus/load": BUS_LOAD,
    "/log": LOG,
}
