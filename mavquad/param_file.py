"""Tunable-parameter files: ``NAME VALUE`` per line, ``#`` comments (MAVProxy's ``param save`` format).

QGroundControl's tab-separated export (``sysid compid NAME VALUE type``) is read too. Loading is
all-or-nothing: any unknown name or bad value rejects the file with its line number.
"""

from __future__ import annotations

import math
from pathlib import Path

from mavquad.autopilot.tunables import TUNABLES, TunableError, by_name
from mavquad.params import ParamsError

__all__ = ["read_param_file", "write_param_file"]


def read_param_file(path: Path) -> dict[str, float]:
    """Values by name from ``path``, each checked against its tunable's type and bounds."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ParamsError(f"{path}: cannot read ({exc.strerror})") from None
    values: dict[str, float] = {}
    for n, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.split("\t") if text.count("\t") >= 4 else text.replace(",", " ").split()
        name, raw = (fields[2], fields[3]) if len(fields) >= 5 else (fields[0], fields[1] if len(fields) > 1 else "")
        try:
            value = float(raw)
            values[name] = by_name(name).check(value)
        except ValueError as exc:
            reason = exc if isinstance(exc, TunableError) else f"{name}: value {raw!r} is not a number"
            raise ParamsError(f"{path}:{n}: {reason}") from None
    return values


def write_param_file(path: Path, values: dict[str, float]) -> None:
    """Write every tunable (MAVProxy format, integers without a decimal point)."""
    out = ["# mavquad parameters: NAME VALUE (MAVProxy 'param load' reads this)"]
    for t in TUNABLES:
        v = values[t.name]
        if not math.isnan(v):
            out.append(f"{t.name:<16} {int(v) if t.is_int else repr(v)}")
    path.write_text("\n".join(out) + "\n")
