"""A small declarative validator: every error names the file, the field path and the reason."""

from __future__ import annotations

import math
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration: `file: field.path: reason`."""

    def __init__(self, file: str, path: str, reason: str):
        self.file, self.path, self.reason = file, path, reason
        where = f"{file}: " if file else ""
        super().__init__(f"{where}{path or '<top>'}: {reason}")


class Spec:
    def check(self, value: Any, path: str, file: str) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> str:
        return type(self).__name__


class Number(Spec):
    """A real number (bools rejected), with optional bounds; integer=True demands a whole number."""

    def __init__(self, *, min=None, max=None, gt=None, integer=False):
        self.min, self.max, self.gt, self.integer = min, max, gt, integer

    def describe(self) -> str:
        parts = ["an integer" if self.integer else "a number"]
        if self.gt is not None:
            parts.append(f"> {self.gt}")
        if self.min is not None:
            parts.append(f">= {self.min}")
        if self.max is not None:
            parts.append(f"<= {self.max}")
        return " ".join(parts)

    def check(self, value, path, file):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if ok and self.integer and float(value) != int(value):
            ok = False
        if ok and ((self.gt is not None and not value > self.gt) or (self.min is not None and value < self.min)
                   or (self.max is not None and value > self.max)):
            ok = False
        if not ok:
            raise ConfigError(file, path, f"must be {self.describe()}, got {value!r}")
        return int(value) if self.integer else float(value)


class Choice(Spec):
    def __init__(self, *options: str):
        self.options = options

    def check(self, value, path, file):
        if value not in self.options:
            shown = ", ".join(str(o).lower() if isinstance(o, bool) else str(o) for o in self.options)
            raise ConfigError(file, path, f"must be one of {shown}; got {value!r}")
        return value


class Nullable(Spec):
    def __init__(self, inner: Spec):
        self.inner = inner

    def check(self, value, path, file):
        return None if value is None else self.inner.check(value, path, file)


class Interval(Spec):
    """[low, high] with low <= high, each checked by `item`."""

    def __init__(self, item: Spec):
        self.item = item

    def check(self, value, path, file):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ConfigError(file, path, f"must be a [low, high] pair, got {value!r}")
        lo = self.item.check(value[0], f"{path}[0]", file)
        hi = self.item.check(value[1], f"{path}[1]", file)
        if lo > hi:
            raise ConfigError(file, path, f"bounds inverted: low {lo} > high {hi}")
        return [lo, hi]


class Sequence(Spec):
    def __init__(self, item: Spec, min_len: int = 1):
        self.item, self.min_len = item, min_len

    def check(self, value, path, file):
        if not isinstance(value, (list, tuple)) or len(value) < self.min_len:
            raise ConfigError(file, path, f"must be a list of at least {self.min_len} item(s), got {value!r}")
        return [self.item.check(v, f"{path}[{i}]", file) for i, v in enumerate(value)]


class Fields(Spec):
    """A mapping with known keys; `required` keys must be present, others take their defaults.

    Unknown keys are an error (a typo must not pass silently).
    """

    def __init__(self, fields: dict[str, Spec], defaults: dict[str, Any] | None = None):
        self.fields, self.defaults = fields, defaults or {}

    def check(self, value, path, file):
        if value is None and all(k in self.defaults for k in self.fields):
            value = {}
        if not isinstance(value, dict):
            raise ConfigError(file, path, f"must be a mapping, got {type(value).__name__} {value!r}")
        for key in value:
            if key not in self.fields:
                raise ConfigError(file, _join(path, str(key)),
                                  f"unknown field; known fields: {', '.join(self.fields)}")
        out = {}
        for key, spec in self.fields.items():
            p = _join(path, key)
            if key in value:
                out[key] = spec.check(value[key], p, file)
            elif key in self.defaults:
                out[key] = spec.check(self.defaults[key], p, file)
            else:
                raise ConfigError(file, p, "missing required field")
        return out


class MapOf(Spec):
    """A mapping whose keys come from a fixed set, each value checked by `item`."""

    def __init__(self, keys: tuple[str, ...], item: Spec):
        self.keys, self.item = keys, item

    def check(self, value, path, file):
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise ConfigError(file, path, f"must be a mapping, got {value!r}")
        out = {}
        for k, v in value.items():
            if k not in self.keys:
                raise ConfigError(file, _join(path, str(k)), f"unknown key; known: {', '.join(self.keys)}")
            out[k] = self.item.check(v, _join(path, k), file)
        return out


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


# the bounds most fields take, shared by the run and bench schemas
POS = Number(gt=0)
NONNEG = Number(min=0)
REAL = Number()
