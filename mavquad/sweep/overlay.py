"""The linear prediction for each flight of a sweep grid: the boundary that ``mavquad sweep --boundary`` draws.

Each flight's own model and controller (as flown: mixer, gains, the airframe the controller was
built for) is linearised at hover (``mavquad.stability``, the setpoint of ``stability_map``) and its
verdict taken as ``simulate`` flies it: the law held over its controller period of RK4 steps at
the flight's ``dt_s`` and ``controller_rate_hz``. The linearisation depends on neither, so flights
that differ only in run settings (rate, step, duration, reference, initial offsets, limits) share
one. A flight whose loop has no hover equilibrium gets no verdict (``stable`` None).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from mavquad.batch import FlightConfig
from mavquad.stability import Linearization, analyse, linearize
from mavquad.stability_map import HOVER_SETPOINT
from mavquad.sweep.keys import Value

__all__ = ["Prediction", "predict"]

# keys that change how a loop is flown, not the loop: they do not change the linearisation
_RUN_KEYS = ("controller.rate_hz",)
_RUN_PREFIXES = ("sim.", "reference.", "init.", "limits.")


@dataclass(frozen=True, slots=True)
class Prediction:
    """One flight's linear verdict: stable (None: no hover equilibrium) and the RK4 map's spectral radius."""

    stable: bool | None
    radius: float  # max |z| per controller period, as flown (NaN without a trim)


def _plant_key(values: Mapping[str, Value]) -> tuple[tuple[str, Value], ...]:
    return tuple(sorted((k, v) for k, v in values.items()
                        if k not in _RUN_KEYS and not k.startswith(_RUN_PREFIXES)))


def predict(rows: Sequence[Mapping[str, Value]], configs: Sequence[FlightConfig]) -> list[Prediction]:
    """The linear verdict of every flight (``rows[i]`` the varied values that built ``configs[i]``)."""
    lins: dict[tuple[tuple[str, Value], ...], Linearization | None] = {}
    out = []
    for values, c in zip(rows, configs, strict=True):
        key = _plant_key(values)
        if key not in lins:
            try:
                lins[key] = linearize(c.model, c.controller, HOVER_SETPOINT)
            except ValueError:  # no hover equilibrium (e.g. a rotor limit below the hover speed)
                lins[key] = None
        lin = lins[key]
        if lin is None:
            out.append(Prediction(None, math.nan))
            continue
        r = analyse(c.model, c.controller, HOVER_SETPOINT, dt_s=c.dt_s, controller_rate_hz=c.controller_rate_hz,
                    lin=lin)
        out.append(Prediction(r.stable, abs(r.rk4.critical)))
    return out
