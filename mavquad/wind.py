"""The air velocity at the vehicle: steady wind, a 1-cosine gust and Dryden turbulence, seeded.

``WindField(params).sample(t_s, pos_ned, vel_ned, dt_s)`` returns the velocity of the air (world
NED, m/s, the direction it blows TO) that the caller writes into the plant's wind slots
(``models.kernels.WIND``) between kernel calls, at the navigation rate. Three parts, summed:

* steady: SIM_WIND_SPD from SIM_WIND_DIR (meteorological: the direction it comes FROM, 0 = from
  North) at the elevation SIM_WIND_DIR_Z (+90 = pure updraft), with ArduPilot SITL's altitude
  profiles SIM_WIND_T (0 square root below SIM_WIND_T_ALT, 1 none, 2 linear by SIM_WIND_T_COEF);
* gust: one horizontal 1-cosine gust, 0.5 G (1 - cos(2 pi (t - t0) / T)) for t0 <= t <= t0 + T;
* turbulence: the Dryden low-altitude model (MIL-F-8785C, MIL-HDBK-1797), its three shaping filters
  discretised exactly for the step and the airspeed through the frozen field.

The model, the parameters and their mapping onto the Dryden intensities are in docs/realism.md.
Parameters are validated on construction (:class:`WindParams`): a ValueError names the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["BOUNDS", "FT_M", "H_MAX_FT", "H_MIN_FT", "V_MIN_M_S", "WindField", "WindParams", "dryden_scales",
           "param_name"]

FT_M = 0.3048  # one foot, m
H_MIN_FT, H_MAX_FT = 10.0, 1000.0  # the low-altitude model's range; the altitude is clamped into it
H_REF_FT = 20.0  # SIM_WIND_TURB is the horizontal intensity at this height (W20's reference)
V_MIN_M_S = 1.0  # floor of the airspeed through the frozen field (a hovering vehicle in calm air)
RETUNE = 0.01  # relative change of altitude or airspeed after which the filters are recomputed
_ROWS = 204  # random deviates are drawn in blocks of _ROWS x 5 (1020)
_SQRT1_5 = math.sqrt(1.5)
_C2 = (1.0 - math.sqrt(3.0)) / 2.0
_RHO = 1.0 / math.sqrt(2.0)  # correlation of the two normalised states of a second-order filter
_ZERO = (0.0, 0.0, 0.0)

# field: (lowest, highest, integer); every parameter is refused outside its range, and if not finite
BOUNDS: dict[str, tuple[float, float, bool]] = {
    "wind_spd": (0.0, 50.0, False),
    "wind_dir": (0.0, 360.0, False),
    "wind_dir_z": (-90.0, 90.0, False),
    "wind_turb": (0.0, 20.0, False),
    "wind_t": (0.0, 2.0, True),
    "wind_t_alt": (1.0, 1000.0, False),
    "wind_t_coef": (-1.0, 1.0, False),
    "wind_g_spd": (0.0, 50.0, False),
    "wind_g_dir": (0.0, 360.0, False),
    "wind_g_t0": (0.0, 1.0e6, False),
    "wind_g_dur": (0.1, 600.0, False),
}


def param_name(field: str) -> str:
    """The parameter name of a :class:`WindParams` field: ``wind_spd`` -> ``SIM_WIND_SPD``."""
    return "SIM_" + field.upper()


@dataclass(frozen=True, slots=True, kw_only=True)
class WindParams:
    """The wind's parameters, named as ArduPilot SITL's (field ``wind_spd`` is SIM_WIND_SPD).

    The defaults are calm air. ArduPilot's own defaults differ in SIM_WIND_T (0 there: the square-root
    profile, which gives 41 % of SIM_WIND_SPD at 10 m); here the steady wind is uniform unless asked.
    """

    wind_spd: float = 0.0  # SIM_WIND_SPD, m/s: steady wind speed (along DIR and DIR_Z)
    wind_dir: float = 180.0  # SIM_WIND_DIR, deg: the direction it comes FROM, 0 = North, 90 = East
    wind_dir_z: float = 0.0  # SIM_WIND_DIR_Z, deg: elevation of the wind vector, +90 = pure updraft
    wind_turb: float = 0.0  # SIM_WIND_TURB, m/s: Dryden sigma_u = sigma_v at 20 ft (6.1 m); 0 = none
    wind_t: float = 1.0  # SIM_WIND_T: steady profile 0 = sqrt(h / T_ALT) below T_ALT, 1 = none, 2 = linear
    wind_t_alt: float = 60.0  # SIM_WIND_T_ALT, m: where the profile reaches SIM_WIND_SPD
    wind_t_coef: float = 0.01  # SIM_WIND_T_COEF, (m/s)/m: linear profile slope, SPD + (h - T_ALT) COEF
    wind_g_spd: float = 0.0  # SIM_WIND_G_SPD, m/s: peak of the 1-cosine gust; 0 = no gust
    wind_g_dir: float = 180.0  # SIM_WIND_G_DIR, deg: the direction the gust comes FROM
    wind_g_t0: float = 0.0  # SIM_WIND_G_T0, s: start of the gust, simulated time
    wind_g_dur: float = 2.0  # SIM_WIND_G_DUR, s: length of the gust
    seed: int = 0  # seed of the turbulence's random generator

    def __post_init__(self) -> None:
        for name, (lo, hi, integer) in BOUNDS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{param_name(name)}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{param_name(name)}: must be finite, got {value!r}")
            if not lo <= value <= hi:
                raise ValueError(f"{param_name(name)}: {value} outside [{lo:g}, {hi:g}]")
            if integer and value != int(value):
                raise ValueError(f"{param_name(name)}: must be an integer, got {value}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise ValueError(f"seed: must be a non-negative integer, got {self.seed!r}")

    @property
    def calm(self) -> bool:
        """No steady wind, no gust, no turbulence: the air is still everywhere."""
        return self.wind_spd == 0.0 and self.wind_g_spd == 0.0 and self.wind_turb == 0.0


def dryden_scales(h_ft: float, turb_m_s: float) -> tuple[float, float, float, float]:
    """Dryden low-altitude intensities and scales (sigma_u = sigma_v, sigma_w in m/s; L_u = L_v, L_w in m).

    MIL-HDBK-1797 with h in ft, clamped to [10, 1000]: L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
    L_w = h, sigma_w = 0.1 W20, sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4. SIM_WIND_TURB is
    sigma_u at 20 ft, which fixes W20 = 10 SIM_WIND_TURB (0.177 + 0.000823 * 20)^0.4.
    """
    h = min(max(h_ft, H_MIN_FT), H_MAX_FT)
    k = 0.177 + 0.000823 * h
    sigma_w = turb_m_s * (0.177 + 0.000823 * H_REF_FT) ** 0.4
    return sigma_w / k**0.4, sigma_w, h / k**1.2 * FT_M, h * FT_M


def _tail(n: int, u: float) -> float:
    """1 - exp(-u) sum_{k<=n} u^k / k! (the Poisson tail), without cancellation for small u.

    Below u = 0.05 the tail's own series, exp(-u) sum_{k>n} u^k / k!, to 7 terms (relative error < 1e-12);
    above, the direct form loses at most 1e-16 / (u^3 / 6) < 1e-11 relative.
    """
    e = math.exp(-u)
    if u >= 0.05:
        head, term = 0.0, 1.0
        for k in range(n + 1):
            head += term
            term *= u / (k + 1)
        return 1.0 - e * head
    s = 1.0
    for k in range(n + 7, n + 1, -1):  # Horner: 1 + u/(n+2) (1 + u/(n+3) (1 + ...))
        s = 1.0 + u / k * s
    return e * u ** (n + 1) / math.factorial(n + 1) * s


def _second_order(x: float) -> tuple[float, float, float, float, float]:
    """Exact step of H(s) = (1 + sqrt(3) T s) / (1 + T s)^2 in normalised states, x = dt / T.

    The filter is the chain z1' = -z1/T + noise, z2' = -z2/T + z1 (scaled to unit stationary
    variance, correlation 1/sqrt(2)); over a step z(k+1) = e [[1, 0], [sqrt(2) x, 1]] z(k) + L n with
    e = exp(-x) and L the Cholesky factor of the step's noise covariance. Returns (e, m21, l11, l21, l22).
    """
    e = math.exp(-x)
    f0, f1, f2 = _tail(0, 2 * x), _tail(1, 2 * x), _tail(2, 2 * x)
    l11 = math.sqrt(f0)
    l21 = f1 / (math.sqrt(2.0) * l11)
    l22 = math.sqrt(max((2.0 * f0 * f2 - f1 * f1) / (2.0 * f0), 0.0))
    return e, math.sqrt(2.0) * x * e, l11, l21, l22


class WindField:
    """The wind along one vehicle's path; ``sample`` once per navigation step (plain floats, cheap)."""

    def __init__(self, params: WindParams, seed: int | None = None) -> None:
        """``seed`` overrides ``params.seed`` (a run-wide ``--seed``)."""
        self.params = params
        self._calm = params.calm
        self._rng = np.random.default_rng(params.seed if seed is None else seed)
        self._rows: list[list[float]] = []
        self._row = 0
        d, z = math.radians(params.wind_dir), math.radians(params.wind_dir_z)
        self._steady = (-math.cos(d) * math.cos(z), -math.sin(d) * math.cos(z), -math.sin(z))  # unit, blows TO
        g = math.radians(params.wind_g_dir)
        self._gust = (-math.cos(g), -math.sin(g))
        # turbulence axes: u along the horizontal steady wind (North if there is none), v to its right, w down
        horizontal = params.wind_spd * math.cos(z) > 0.0
        self._cu, self._su = (-math.cos(d), -math.sin(d)) if horizontal else (1.0, 0.0)
        n0, n1, n2, n3, n4 = self._normals()  # start in the stationary distribution: no spin-up
        self._u = n0
        self._v1, self._v2 = n1, _RHO * n1 + _RHO * n2
        self._w1, self._w2 = n3, _RHO * n3 + _RHO * n4
        self._band = (1.0, -1.0, 1.0, -1.0, -1.0)  # (h_lo, h_hi, V_lo, V_hi, dt): empty, tune on first use
        self._coef: tuple[float, ...] = ()

    def _normals(self) -> list[float]:
        if self._row == len(self._rows):
            self._rows = self._rng.standard_normal((_ROWS, 5)).tolist()
            self._row = 0
        self._row += 1
        return self._rows[self._row - 1]

    def _tune(self, h_ft: float, airspeed: float, dt_s: float) -> None:
        """Recompute the filters for this altitude, airspeed and step (within RETUNE they are reused)."""
        h = min(max(h_ft, H_MIN_FT), H_MAX_FT)
        sigma_uv, sigma_w, l_uv, l_w = dryden_scales(h, self.params.wind_turb)
        a = math.exp(-airspeed * dt_s / l_uv)
        self._coef = (sigma_uv, sigma_w, a, math.sqrt(-math.expm1(-2.0 * airspeed * dt_s / l_uv)),
                      *_second_order(airspeed * dt_s / l_uv), *_second_order(airspeed * dt_s / l_w))
        lo, hi = 1.0 - RETUNE, 1.0 + RETUNE
        h_lo = -math.inf if h == H_MIN_FT else h * lo  # outside the range the clamp holds: stay tuned
        h_hi = math.inf if h == H_MAX_FT else h * hi
        self._band = (h_lo, h_hi, airspeed * lo, airspeed * hi, dt_s)

    def sample(self, t_s: float, pos_ned: Sequence[float], vel_ned: Sequence[float],
               dt_s: float) -> tuple[float, float, float]:
        """Air velocity (NED, m/s) at the vehicle at time ``t_s``; advances the turbulence by ``dt_s``.

        Calm parameters return exactly (0.0, 0.0, 0.0). The altitude is -pos_ned[2] (above home).
        """
        if self._calm:
            return _ZERO
        p = self.params
        alt = -pos_ned[2]
        spd = p.wind_spd
        if p.wind_t == 0.0 and alt < p.wind_t_alt:
            spd *= math.sqrt(max(alt / p.wind_t_alt, 0.0))
        elif p.wind_t == 2.0:
            spd = max(spd + (alt - p.wind_t_alt) * p.wind_t_coef, 0.0)
        wn, we, wd = spd * self._steady[0], spd * self._steady[1], spd * self._steady[2]
        if p.wind_g_spd > 0.0 and p.wind_g_t0 <= t_s <= p.wind_g_t0 + p.wind_g_dur:
            g = 0.5 * p.wind_g_spd * (1.0 - math.cos(2.0 * math.pi * (t_s - p.wind_g_t0) / p.wind_g_dur))
            wn += g * self._gust[0]
            we += g * self._gust[1]
        if p.wind_turb == 0.0:
            return wn, we, wd
        vn, ve, vd = vel_ned[0] - wn, vel_ned[1] - we, vel_ned[2] - wd
        airspeed = max(math.sqrt(vn * vn + ve * ve + vd * vd), V_MIN_M_S)
        h_ft = alt / FT_M
        b = self._band
        if not (b[0] <= h_ft <= b[1] and b[2] <= airspeed <= b[3] and dt_s == b[4]):
            self._tune(h_ft, airspeed, dt_s)
        s_uv, s_w, a, bu, ev, mv, p11, p21, p22, ew, mw, q11, q21, q22 = self._coef
        n0, n1, n2, n3, n4 = self._normals()
        self._u = a * self._u + bu * n0
        v1 = self._v1
        self._v1 = ev * v1 + p11 * n1
        self._v2 = mv * v1 + ev * self._v2 + p21 * n1 + p22 * n2
        w1 = self._w1
        self._w1 = ew * w1 + q11 * n3
        self._w2 = mw * w1 + ew * self._w2 + q21 * n3 + q22 * n4
        tu = s_uv * self._u
        tv = s_uv * (_SQRT1_5 * self._v1 + _C2 * self._v2)
        tw = s_w * (_SQRT1_5 * self._w1 + _C2 * self._w2)
        return (wn + self._cu * tu - self._su * tv, we + self._su * tu + self._cu * tv, wd + tw)
