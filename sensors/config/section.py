"""Reading one TOML table: every problem collected, each naming its key.

``[vehicle].mass_kg: expected a finite number > 0, got -1``: the problems of a whole file are
appended to one list, so a file is reported at once and never with a traceback.
"""

from __future__ import annotations

import math
from typing import Any


class ConfigError(Exception):
    """A configuration file is wrong; ``str()`` lists every problem, one per line."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        super().__init__("\n".join(f"{source}: {p}" for p in problems))


_MISSING = object()


class Section:
    """A TOML table being read; problems are appended to a list shared by the whole file."""

    def __init__(self, data: Any, name: str, problems: list[str]):
        self.name = name
        self.problems = problems
        if not isinstance(data, dict):
            self.fail("", f"expected a table, got {data!r}")
            data = {}
        self.data = data
        self._read: set[str] = set()

    def _key(self, key: str) -> str:
        if not self.name:
            return key
        return f"[{self.name}].{key}" if key else f"[{self.name}]"

    def fail(self, key: str, message: str) -> None:
        self.problems.append(f"{self._key(key)}: {message}")

    def _get(self, key: str, default: Any) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            self.fail(key, "missing")
        return default

    def has(self, key: str) -> bool:
        return key in self.data

    def given(self, key: str) -> bool:
        """Whether the table has the key, which counts as read (no "unknown key")."""
        self._read.add(key)
        return key in self.data

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self._get(key, default)
        if value is _MISSING:
            return math.nan
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and not (positive and value <= 0)
        ok = ok and (min is None or value >= min) and (max is None or value <= max)
        if not ok:
            bounds = " > 0" if positive else ""
            if min is not None or max is not None:
                bounds += f" in [{'-inf' if min is None else min}, {'inf' if max is None else max}]"
            self.fail(key, f"expected a finite number{bounds}, got {value!r}")
            return math.nan
        return float(value)

    def integer(self, key: str, default: Any = _MISSING, *, min: int | None = None) -> int:
        value = self._get(key, default)
        if value is _MISSING:
            return 0
        if (
            not isinstance(value, int)
            or isinstance(value, bool)
            or (min is not None and value < min)
        ):
            bound = "" if min is None else f" >= {min}"
            self.fail(key, f"expected an integer{bound}, got {value!r}")
            return 0
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self._get(key, default)
        if value is _MISSING:
            return False
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false, got {value!r}")
            return False
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> str:
        value = self._get(key, default)
        if value is _MISSING:
            return ""
        if not isinstance(value, str) or (choices and value not in choices):
            expected = f"one of {', '.join(repr(c) for c in choices)}" if choices else "a string"
            self.fail(key, f"expected {expected}, got {value!r}")
            return choices[0] if choices else ""
        return value

    def vector(self, key: str, default: Any = _MISSING, *, n: int = 3, unit: bool = False) -> tuple:
        value = self._get(key, default)
        if value is _MISSING:
            return (math.nan,) * n
        ok = (
            isinstance(value, list | tuple)
            and len(value) == n
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            and all(math.isfinite(v) for v in value)
        )
        if ok and unit and math.hypot(*value) < 1e-9:
            ok = False
        if not ok:
            what = f"a list of {n} finite numbers" + (" (non-zero)" if unit else "")
            self.fail(key, f"expected {what}, got {value!r}")
            return (math.nan,) * n
        values = tuple(float(v) for v in value)
        if unit:
            norm = math.hypot(*values)
            values = tuple(v / norm for v in values)
        return values

    def string_list(
        self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()
    ) -> tuple[str, ...]:
        value = self._get(key, default)
        if value is _MISSING:
            return ()
        ok = isinstance(value, list | tuple) and all(
            isinstance(v, str) and (not choices or v in choices) for v in value
        )
        if not ok:
            expected = ", ".join(choices) if choices else "strings"
            self.fail(key, f"expected a list of {expected}, got {value!r}")
            return ()
        return tuple(value)

    def table(self, key: str, *, optional: bool = False) -> Section:
        value = self._get(key, {} if optional else _MISSING)
        name = f"{self.name}.{key}" if self.name else key
        return Section({} if value is _MISSING else value, name, self.problems)

    def tables(self, key: str, *, min_count: int = 0) -> list[Section]:
        value = self._get(key, _MISSING if min_count else [])
        if value is _MISSING:
            return []
        if not isinstance(value, list):
            self.fail(key, f"expected an array of tables ([[{key}]]), got {value!r}")
            return []
        if len(value) < min_count:
            self.fail(key, f"expected at least {min_count} entries, got {len(value)}")
        prefix = f"{self.name}.{key}" if self.name else key
        return [Section(v, f"{prefix}[{i}]", self.problems) for i, v in enumerate(value)]

    def unread(self) -> list[str]:
        """The keys nobody has read."""
        return [key for key in self.data if key not in self._read]

    def finish(self) -> None:
        """Flag keys nobody read: a typo must not silently fall back to a default."""
        for key in self.unread():
            self.fail(key, "unknown key")
