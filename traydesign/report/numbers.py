"""Numbers for the report's tables: one formatter, so every section prints alike.

* :func:`fmt` gives ``digits`` significant figures in positional notation (``1130``, ``0.0452``);
  only magnitudes below 1e-4 or from 1e6 up use a power of ten (``1.6×10⁻⁹``), which never
  breaks across lines;
* :func:`fmt_fixed` gives a fixed number of decimals and says ``< 0.01`` instead of printing a
  value below the shown resolution (a simulated error of 1e-14 m is zero to any instrument);
* :func:`fmt_time` prints a duration in one given unit, so a column or a table never mixes ns
  and µs for the same quantity.

Measured timings are machine-dependent: a section shows them only through ``Doc.timing`` (the
report's one timings table), see :mod:`traydesign.report.document`.
"""

from __future__ import annotations

import math
from typing import Any

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
#: seconds per unit of :func:`fmt_time`
TIME_UNITS = {"ns": 1e-9, "µs": 1e-6, "ms": 1e-3, "s": 1.0}


def _number(x: Any) -> float | str | None:
    """``None`` for absent or non-finite, the text for a non-number, else the float."""
    if x is None:
        return None
    if isinstance(x, bool):
        return "yes" if x else "no"
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f if math.isfinite(f) else None


def _with_unit(s: str, unit: str) -> str:
    return f"{s} {unit}".strip()


def significant(f: float, digits: int = 4, signed: bool = False) -> str:
    """``f`` to ``digits`` significant figures, positional for 1e-4 <= |f| < 1e6, trailing zeros
    dropped (``significant(1131.7, 3) == '1130'``, ``significant(1.609e-9, 3) == '1.61×10⁻⁹'``)."""
    digits = max(1, int(digits))
    sign = "+" if signed and f > 0 else ""
    if f == 0:
        return "0"
    a = abs(f)
    exp = math.floor(math.log10(a))
    rounded = round(f, digits - 1 - exp)
    if rounded != 0 and math.floor(math.log10(abs(rounded))) > exp:  # 9.996 -> 10.00
        exp += 1
    if 1e-4 <= a and exp < 6:
        decimals = max(0, digits - 1 - exp)
        s = f"{rounded:.{decimals}f}"
        if "." in s:
            s = s.rstrip("0").rstrip(".")
        return sign + s
    mant, e = f"{f:.{digits - 1}e}".split("e")  # the e-format rounds the mantissa and carries
    if "." in mant:
        mant = mant.rstrip("0").rstrip(".")
    return f"{sign}{mant}×10{str(int(e)).translate(_SUPERSCRIPT)}"


def fmt(x: Any, digits: int = 4, unit: str = "", signed: bool = False) -> str:
    """A number for a table cell: ``digits`` significant figures (see :func:`significant`), '–'
    when absent or not finite, 'yes'/'no' for booleans, text as it is."""
    v = _number(x)
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    return _with_unit(significant(v, digits, signed), unit)


def fmt_fixed(x: Any, decimals: int = 2, unit: str = "", signed: bool = False) -> str:
    """``x`` with ``decimals`` decimals; a non-zero value that would print as zero is shown as
    ``< 0.01`` (for 2 decimals), never as ``0.00`` or ``1e-14``."""
    v = _number(x)
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    step = 10.0 ** -decimals
    if v != 0 and abs(v) < step / 2:
        return _with_unit(f"{'> -' if v < 0 else '< '}{step:.{decimals}f}", unit)
    return _with_unit(f"{v:+.{decimals}f}" if signed else f"{v:.{decimals}f}", unit)


def fmt_time(seconds: Any, unit: str = "µs", digits: int = 3) -> str:
    """A measured duration in ``unit`` (ns, µs, ms or s) with ``digits`` significant figures."""
    if unit not in TIME_UNITS:
        raise ValueError(f"unit: {unit!r} is not one of {', '.join(TIME_UNITS)}")
    v = _number(seconds)
    if not isinstance(v, float):
        return fmt(v)
    return fmt(v / TIME_UNITS[unit], digits, unit)


def fmt_value(v: Any) -> str:
    """A claim's paper/measured value, whatever its JSON type (number, list, text)."""
    if isinstance(v, list):
        return ", ".join(fmt_value(x) for x in v) if v else "none"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {fmt_value(x)}" for k, x in v.items())
    if isinstance(v, str):
        return v
    return fmt(v)
