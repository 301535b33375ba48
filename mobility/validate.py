"""Table-driven checks of the numbers of ``mission.toml`` and of vehicle tables: every numeric key
has a ``Range`` (finite, physical bounds, unit); a value outside it is an ``InputError`` naming the
file, the key's path (``atmosphere.temperature_c``, ``vehicle.gears[2].efficiency``) and the range.

NaN, ±inf and 1e308 are numbers to TOML; they are refused here, never passed on to give "ok"
missions with NaN results or a disabled filter. The bounds are physical limits with a margin, not
typical values: a value inside them is possible, one outside cannot be meant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from mobility.errors import InputError


@dataclass(frozen=True)
class Range:
    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False  # lo itself excluded
    hi_open: bool = False
    integer: bool = False

    def text(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        lo = "(" if self.lo_open else "["
        hi = ")" if self.hi_open else "]"
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind} in {lo}{self.lo:g}, {self.hi:g}{hi}{unit}"

    def contains(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        ok_lo = v > self.lo if self.lo_open else v >= self.lo
        ok_hi = v < self.hi if self.hi_open else v <= self.hi
        return ok_lo and ok_hi and (not self.integer or float(v).is_integer())


def number(src: Any, key: str, value: Any, rng: Range) -> float:
    """``value`` as a float (an int for integer ranges) if it is a number within ``rng``, else
    ``InputError(src, "'<key>' must be <range>, got <value>")``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not rng.contains(float(value)):
        raise InputError(src, f"'{key}' must be {rng.text()}, got {value!r}")
    return int(value) if rng.integer else float(value)


def one_of(src: Any, key: str, value: Any, choices, where: str = "") -> Any:
    """``value`` if it is one of the names ``choices``, else ``InputError(src, "<where>'<key>' must
    be one of (...), got <value>")`` (a value of another type included: a list is not a name)."""
    names = tuple(choices)
    if not isinstance(value, str) or value not in names:
        raise InputError(src, f"{where}'{key}' must be one of {names}, got {value!r}")
    return value


def table(src: Any, key: str, value: Any) -> dict:
    if not isinstance(value, dict):
        raise InputError(src, f"'{key}' must be a table, got {value!r}")
    return value


def known_keys(src: Any, where: str, d: dict, known) -> None:
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise InputError(src, f"unknown key(s) {unknown} in {where}; known keys: {sorted(known)}")


def bins(src: Any, key: str, value: Any) -> tuple[float, ...]:
    """Duty-cycle bin edges (kW): at least two numbers (``inf``/``-inf`` or the strings "inf",
    "-inf" at the ends), increasing, no NaN."""
    if not isinstance(value, list) or len(value) < 2:
        raise InputError(src, f"'{key}' must be a list of at least two increasing edges in kW, got {value!r}")
    out = []
    for i, b in enumerate(value):
        if b in ("inf", "+inf", "-inf"):
            b = float(b)
        if isinstance(b, bool) or not isinstance(b, int | float) or math.isnan(b):
            raise InputError(src, f"'{key}[{i}]' must be a number in kW (or \"inf\"/\"-inf\"), got {b!r}")
        out.append(float(b))
    if any(b2 <= b1 for b1, b2 in zip(out, out[1:])):
        raise InputError(src, f"'{key}' must increase, got {value!r}")
    if any(math.isinf(b) for b in out[1:-1]):
        raise InputError(src, f"'{key}': only the first and last edges may be infinite, got {value!r}")
    return tuple(out)
