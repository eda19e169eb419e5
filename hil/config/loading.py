"""Reading config files: YAML (1e-3 read as a float), named sections under CONFIG_DIR, `extends`
and `--set` assignment. Nothing here validates a section's fields (run.py, bench.py do)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import yaml

from hil.config.schema import ConfigError

CONFIG_DIR = Path(os.environ.get("HIL_CONFIG_DIR", Path(__file__).resolve().parents[2] / "configs"))


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-3 and 5E6 as floats (YAML 1.1 demands a dot)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def parse_yaml(text: str):
    return yaml.load(text, Loader=_Loader)


SECTION_DIRS = {"motor": "motors", "scenario": "scenarios", "tuner": "tuner"}


def section_path(section: str, name: str) -> Path:
    """configs/<dir>/<name>.yaml of a named motor, scenario or tuner."""
    return CONFIG_DIR / SECTION_DIRS[section] / f"{name}.yaml"


def read_yaml(path: Path):
    """The parsed YAML of a file; ConfigError if it is missing, unreadable or not YAML."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except OSError as e:
        raise ConfigError(str(path), "", f"cannot read: {e.strerror}") from None
    try:
        return parse_yaml(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(str(path), "", f"not valid YAML{where}: {getattr(e, 'problem', e)}") from None


def raw_section(section: str, ref, base: Path | None, seen: frozenset = frozenset(),
                file: str = "") -> tuple[dict, str]:
    """(raw mapping, source file) of a section reference, unvalidated; `extends: NAME` resolved.

    `file` is the run file that holds the reference: it names inline sections in messages.
    """
    if isinstance(ref, dict):
        return dict(ref), f"{file} (inline {section})" if file else f"<inline {section}>"
    if not isinstance(ref, str) or not ref:
        raise ConfigError(file, section, f"must be a name, a path or a mapping, got {ref!r}")
    if ref.endswith((".yaml", ".yml")) or "/" in ref:
        path = Path(ref)
        if not path.is_absolute() and base is not None and not path.exists():
            path = base / path
    else:
        path = section_path(section, ref)
        if not path.exists():
            known = sorted(p.stem for p in path.parent.glob("*.yaml"))
            raise ConfigError(file, section, f"no {section} named {ref!r} in {path.parent}; known: {', '.join(known)}")
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(str(path), section, f"must be a mapping, got {type(raw).__name__}")
    if "extends" in raw:  # a variant: the named base, with this file's fields merged over it
        parent = raw.pop("extends")
        if len(seen) > 8 or str(path) in seen:
            raise ConfigError(str(path), "extends", "circular or too deep chain of extends")
        base_raw, _ = raw_section(section, parent, path.parent, seen | {str(path)}, str(path))
        raw = _merge(base_raw, raw)
    return raw, str(path)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def assign(raw: dict, dotted: str, value) -> None:
    """Set raw[a][b][c] = value for dotted "a.b.c" (a --set), making the mappings on the way."""
    keys = dotted.split(".")
    node = raw
    for k in keys[:-1]:
        if not isinstance(node.get(k), dict):
            node[k] = {}
        node = node[k]
    node[keys[-1]] = value
