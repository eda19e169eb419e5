"""Configs: YAML files under configs/, validated on load. Every name is importable from hil.config.

- schema.py: the validator (ConfigError, Number, Choice, Fields, ...; POS, NONNEG, REAL)
- loading.py: reading YAML (read_yaml, parse_yaml), CONFIG_DIR, section_path, `extends`, `--set` (assign)
- run.py: the run schema (motor, scenario, tuner, seed): build_run, load_run, load_section, validate_*
- bench.py: bench configs: load_bench
- bench_sections.py: a bench's bus (bus_section), time mode, link, drive limits, realtime, faults and
  security (security_section)
- axes.py: a bench's axes: axis_view, select_nodes, parse_nodes
"""

from __future__ import annotations

from hil.config.axes import AXIS_FIELDS, axis_view, parse_nodes, select_nodes
from hil.config.bench import BENCH_FIELDS, load_bench
from hil.config.bench_sections import (
    DRIVE_LIMITS,
    FAULT_DIRECTION,
    FAULTS,
    LINK,
    RATE,
    REALTIME,
    REALTIME_SIDE,
    SECURITY,
    TIME_MODES,
    MessageRef,
    bus_section,
)
from hil.config.loading import CONFIG_DIR, SECTION_DIRS, parse_yaml, read_yaml, section_path
from hil.config.run import (
    BLDC_MOTOR,
    DC_MOTOR,
    DC_PARAMS,
    DRIFT_KEYS,
    FACTOR,
    MOTOR_PARAMS,
    OPTIMIZER_NAMES,
    RAMP,
    RUN,
    SCENARIO,
    SECTIONS,
    STEP,
    STRATEGIES,
    TUNER,
    VALIDATORS,
    build_run,
    load_run,
    load_section,
    validate_motor,
    validate_scenario,
    validate_tuner,
)
from hil.config.schema import NONNEG, POS, REAL, ConfigError

__all__ = [
    "ConfigError", "NONNEG", "POS", "REAL",
    "CONFIG_DIR", "SECTION_DIRS", "parse_yaml", "read_yaml", "section_path",
    "BLDC_MOTOR", "DC_MOTOR", "DC_PARAMS", "DRIFT_KEYS", "FACTOR", "MOTOR_PARAMS", "OPTIMIZER_NAMES", "RAMP", "RUN",
    "SCENARIO", "SECTIONS", "STEP", "STRATEGIES", "TUNER", "VALIDATORS", "build_run", "load_run", "load_section",
    "validate_motor", "validate_scenario", "validate_tuner",
    "BENCH_FIELDS", "load_bench",
    "DRIVE_LIMITS", "FAULT_DIRECTION", "FAULTS", "LINK", "RATE", "REALTIME", "REALTIME_SIDE", "SECURITY", "TIME_MODES",
    "MessageRef", "bus_section",
    "AXIS_FIELDS", "axis_view", "parse_nodes", "select_nodes",
]
