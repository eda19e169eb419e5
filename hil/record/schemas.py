"""JSON schemas of the record's channels, so Foxglove and plain MCAP readers open the file.

/can/frames mirrors ROS 2's can_msgs/Frame (id, is_rtr, is_extended, is_error, dlc, data) and
adds direction, bus channel, is_fd, the bus timestamp and a per-direction counter. Numeric arrays
(windows, truth traces) are objects {dtype, shape, base64}: the exact float64 bytes, which cost a
tenth of a JSON number list to write and keep replay bit-exact.
"""

import base64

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

SIGNALS = {
    "title": "hil.Signals",
    "type": "object",
    "properties": {
        "message": {"type": "string"}, "node": {"type": "integer"}, "direction": {"type": "string"},
        "signals": {"type": "object", "additionalProperties": {"type": "number"}},
    },
}

TUNER_CYCLE = {
    "title": "hil.TunerCycle",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "description": "sample of the tuning instant"},
        "t": {"type": "number", "description": "s"},
        "window_seq": {"type": ["integer", "null"]}, "gains_seq": {"type": ["integer", "null"]},
        "node": {"type": ["integer", "null"], "description": "node id of the axis whose tuner decided; "
                 "null or absent (records from before several axes): the config's node_id"},
        "states": {**ARRAY, "description": "window (n+1) x [theta rad, w rad/s, ia A, ib A, integral rad] "
                   "(dc: [ia A, w rad/s, integral rad]), float64"},
        "u": {**ARRAY, "description": "voltage over each window step (V), float64"},
        "state_before": {"type": "object", "description": "generator states at entry: rng (uint64), lozi"},
        "theta_before": {"type": "array"}, "gains_before": {"type": "array"},
        "theta": {"type": "array", "description": "identified Theta"}, "id_cost": {"type": "number"},
        "gains": {"type": "array", "description": "[kp V s/rad, ki V/rad]"}, "pred_cost": {"type": "number"},
        "pred_violations": {"type": "number"}, "evaluations": {"type": "integer"},
        "id_us": {"type": "number"}, "pred_us": {"type": "number"},
        "extra": {"type": "object", "description": "the tuner's reasons, where its options are on: proposed "
                  "(the optimiser's gains before gain_move_fraction), current_cost (rad^2 s: the gains in "
                  "force, predicted), kept, transient (the prediction ran over transient_horizon_s)"},
    },
}

CONFIG = {"title": "hil.Config", "type": "object", "description": "the resolved config of the run"}
SUMMARY = {"title": "hil.Summary", "type": "object", "description": "the run's summary, as printed by --json"}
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

DRIVE_EVENT = {
    "title": "hil.DriveEvent",
    "type": "object",
    "description": "the drive's record: a watchdog fallback or its clearing, at the drive's sample",
    "properties": {"node": {"type": "integer"}, "kind": {"type": "string", "enum": ["fallback", "cleared"]},
                   "sample": {"type": "integer"}, "t": {"type": "number", "description": "simulated time (s)"},
                   "why": {"type": "string"}, "kp": {"type": "number"}, "ki": {"type": "number"}},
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
}
