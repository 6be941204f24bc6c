"""Linear stability of the closed loop at hover: trim, Jacobians, and three sets of eigenvalues.

:func:`linearize` trims model + controller + mixer at a hover setpoint (Newton on the closed loop
f(x, c(x)) = 0) and returns the Jacobians A = df/dx, B = df/dw of the model, K = dc/dx of the
controller and mixer (rotor speeds per state; the demand's Jacobian by differences, the mixer's
analytic), and the closed loop A_cl = A + B K. :func:`analyse` turns them into eigenvalues:

- **continuous**: eig(A_cl), the loop x' = f(x, c(x)) with the law evaluated continuously;
- **ZOH**: the law sampled every T = ``every`` dt with zero-order hold on the exact (continuous)
  linear plant: x_{k+1} = (Phi + Gamma K) x_k, Phi = expm(A T), Gamma = int_0^T expm(A s) ds B;
- **RK4 as flown**: the map ``simulate`` iterates: the law sampled once per controller period and
  held over ``every`` classical RK4 steps of h = dt: per step x' = R x + h S B u with
  R = I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24 and S = I + hA/2 + (hA)^2/6 + (hA)^3/24, so the
  period's map is R^m + sum_{j<m} R^j h S B K;
- and, for the controller every step, **RK4 with the law in every stage**, R(h A_cl), the textbook
  amplification (not what ``simulate`` does: it holds the command through the stages).

The Jacobians are central differences with a step per variable, h_j = eps^(1/3) max(|v_j|, 1) (v in
SI units), Richardson-extrapolated from h_j and h_j / 2 (truncation O(h^4)); the difference between
the extrapolate and the h_j / 2 difference is kept as the error estimate. The mixer's Jacobian is
exact: dw_i/d(demand) = s_i inv_i / (2 |w_i|), valid where w_i^2 is strictly inside its limits; the
linearisation holds only where no rotor is clipped, and the trim reports its margins to the limits.
docs/stability.md has the method, its error and what it says about the paper's finding.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mavquad.control.controllers import Controller
from mavquad.control.reference import ControlSetpoint
from mavquad.models import Model
from mavquad.state import N_STATES, FloatArray

__all__ = ["STATE_NAMES", "EigenSet", "Linearization", "StabilityReport", "Trim", "analyse", "controller_every",
           "jacobian", "linearize", "rk4_map", "trim", "zoh_map"]

STATE_NAMES = ("n", "e", "d", "roll", "pitch", "yaw", "vn", "ve", "vd", "p", "q", "r")
TRIM_TOL = 1e-9  # max |f(x*, w*)| accepted as an equilibrium (SI units of the state derivative)
_EPS3 = np.finfo(float).eps ** (1 / 3)


def jacobian(fun: Callable[[FloatArray], FloatArray], v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Jacobian of ``fun`` at ``v`` and its elementwise error estimate (module docstring: the method)."""
    v = np.asarray(v, dtype=float)
    h = _EPS3 * np.maximum(np.abs(v), 1.0)

    def central(j: int, step: float) -> FloatArray:
        up, down = v.copy(), v.copy()
        up[j] += step
        down[j] -= step
        return (np.asarray(fun(up)) - np.asarray(fun(down))) / (up[j] - down[j])

    coarse = np.column_stack([central(j, h[j]) for j in range(len(v))])
    fine = np.column_stack([central(j, h[j] / 2) for j in range(len(v))])
    return (4 * fine - coarse) / 3, np.abs(fine - coarse) / 3


@dataclass(frozen=True, slots=True)
class Trim:
    """The closed loop's equilibrium: state, rotor speeds, demand, residual and margins to the mixer's clip."""

    x: FloatArray  # (12,) state
    w: FloatArray  # (4,) signed rotor speeds, rad/s
    moment_frd: FloatArray  # (3,) N m demanded
    thrust_n: float  # upward thrust demanded, N
    residual: float  # max |f(x, w)|
    w_limits_rad_s: tuple[float, float]  # the mixer's clip, as |w|
    margin_rad_s: float  # smallest distance of any |w_i| to either limit (negative: clipped)

    @property
    def saturated(self) -> bool:
        """True if a rotor sits at (or beyond) a limit: the linearisation then does not hold."""
        return self.margin_rad_s <= 0.0


def trim(model: Model, controller: Controller, sp: ControlSetpoint, x0: FloatArray | None = None,
         iterations: int = 20) -> Trim:
    """Newton (least squares, so a free position or heading is no obstacle) on f(x, c(x, sp)) = 0.

    Starts from ``x0`` (default: level at rest at the setpoint's position and heading, or at the origin).
    Raises ``ValueError`` if it does not reach ``TRIM_TOL``.
    """
    def closed(x: FloatArray) -> FloatArray:
        return model.derivative(x, controller(x, sp))

    x = _start(sp) if x0 is None else np.array(x0, dtype=float)
    residual = np.abs(closed(x)).max()
    for _ in range(iterations):
        if residual <= TRIM_TOL * 1e-3:
            break
        jac, _ = jacobian(closed, x)
        x = x - np.linalg.lstsq(jac, closed(x), rcond=None)[0]
        residual = np.abs(closed(x)).max()
    if not residual <= TRIM_TOL:
        raise ValueError(f"no hover equilibrium found: max |f| = {residual:.3g} after {iterations} Newton steps")
    w = np.asarray(controller(x, sp), dtype=float)
    moment, thrust = controller.demand(x, sp)
    mixer = controller.mixer
    lo, hi = math.sqrt(mixer.w2_min), math.sqrt(mixer.w2_max)
    margin = float(np.min(np.minimum(np.abs(w) - lo, hi - np.abs(w))))
    return Trim(x, w, np.asarray(moment, dtype=float), float(thrust), float(residual), (lo, hi), margin)


def _start(sp: ControlSetpoint) -> FloatArray:
    """Level at rest, at the setpoint's position and heading where it has them."""
    x = np.zeros(N_STATES)
    if hasattr(sp, "pos_ned"):
        x[0:3] = sp.pos_ned
    x[5] = getattr(sp, "yaw_rad", 0.0)
    return x


@dataclass(frozen=True, slots=True)
class Linearization:
    """Model + controller + mixer linearised at a trim: x' ~ A dx + B dw, dw = K dx, A_cl = A + B K."""

    trim: Trim
    a: FloatArray  # (12, 12) df/dx at (x*, w*)
    b: FloatArray  # (12, 4) df/dw
    k_demand: FloatArray  # (4, 12) d[Mx, My, Mz, T]/dx of the controller
    mixer_jac: FloatArray  # (4, 4) dw/d[Mx, My, Mz, T], exact
    k: FloatArray  # (4, 12) dw/dx = mixer_jac k_demand
    a_cl: FloatArray  # (12, 12)
    error: FloatArray  # (12, 12) estimated absolute error of A_cl (Richardson)


def linearize(model: Model, controller: Controller, sp: ControlSetpoint, x0: FloatArray | None = None) -> Linearization:
    """Trim at ``sp`` and linearise the model, the controller's demand and its mixer there."""
    t = trim(model, controller, sp, x0)

    def demand(x: FloatArray) -> FloatArray:
        moment, thrust = controller.demand(x, sp)
        return np.array([*moment, thrust])

    a, a_err = jacobian(lambda x: model.derivative(x, t.w), t.x)
    b, b_err = jacobian(lambda w: model.derivative(t.x, w), t.w)
    k_demand, k_err = jacobian(demand, t.x)
    mixer = controller.mixer
    mixer_jac = (mixer.spins / (2 * np.abs(t.w)))[:, None] * mixer.inverse
    k = mixer_jac @ k_demand
    error = a_err + b_err @ np.abs(k) + np.abs(b) @ np.abs(mixer_jac) @ k_err
    return Linearization(t, a, b, k_demand, mixer_jac, k, a + b @ k, error)


def zoh_map(lin: Linearization, period_s: float) -> FloatArray:
    """Phi + Gamma K: the law sampled every ``period_s`` with zero-order hold on the exact linear plant."""
    n, m = lin.b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = lin.a
    aug[:n, n:] = lin.b
    e = scipy.linalg.expm(aug * period_s)
    return np.asarray(e[:n, :n] + e[:n, n:] @ lin.k)


def _rk4_polys(a: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """R(hA) and S(hA) of one classical RK4 step (module docstring)."""
    z = h * a
    eye = np.eye(len(a))
    z2 = z @ z
    z3 = z2 @ z
    return eye + z + z2 / 2 + z3 / 6 + z3 @ z / 24, eye + z / 2 + z2 / 6 + z3 / 24


def rk4_map(lin: Linearization, dt_s: float, every: int) -> FloatArray:
    """The controller period's map as ``simulate`` flies it: the law once, held over ``every`` RK4 steps."""
    r, s = _rk4_polys(lin.a, dt_s)
    held = dt_s * s @ lin.b @ lin.k
    power = np.eye(len(r))
    total = np.zeros_like(r)
    for _ in range(every):
        total = total + power @ held
        power = power @ r
    return np.asarray(power + total)


@dataclass(frozen=True, slots=True)
class EigenSet:
    """One set of eigenvalues and its verdict.

    ``discrete``: values are multipliers z per ``period_s`` (stable iff all |z| < 1, margin 1 - max |z|);
    otherwise eigenvalues lambda in 1/s (stable iff all Re < 0, margin -max Re, 1/s). ``mode`` names the
    states that dominate the critical eigenvector; ``lam`` is the continuous eigenvalue of that mode
    (the nearest eigenvector of A_cl) and ``lam_t`` = lam * period_s for the discrete sets.
    """

    name: str
    values: FloatArray  # complex
    discrete: bool
    period_s: float
    stable: bool
    margin: float
    critical: complex
    mode: tuple[str, ...]
    lam: complex


def _dominant_states(v: FloatArray) -> tuple[str, ...]:
    mag = np.abs(v) / np.abs(v).max()
    order = np.argsort(-mag)
    return tuple(STATE_NAMES[i] for i in order if mag[i] >= 0.3)


def _eigen_set(name: str, matrix: FloatArray, discrete: bool, period_s: float,
               cont_values: FloatArray, cont_vectors: FloatArray) -> EigenSet:
    values, vectors = np.linalg.eig(matrix)
    i = int(np.argmax(np.abs(values) if discrete else values.real))
    critical = complex(values[i])
    v = vectors[:, i] / np.linalg.norm(vectors[:, i])
    match = int(np.argmax(np.abs(cont_vectors.conj().T @ v) / np.linalg.norm(cont_vectors, axis=0)))
    if discrete:
        radius = abs(critical)
        return EigenSet(name, values, True, period_s, radius < 1.0, 1.0 - radius, critical, _dominant_states(v),
                        complex(cont_values[match]))
    return EigenSet(name, values, False, 0.0, critical.real < 0.0, -critical.real, critical, _dominant_states(v),
                    critical)


@dataclass(frozen=True, slots=True)
class StabilityReport:
    """The linearisation and its eigenvalue sets for one step and controller rate; ``flown`` is the verdict."""

    linearization: Linearization
    dt_s: float
    every: int  # physics steps per controller sample
    continuous: EigenSet
    zoh: EigenSet
    rk4: EigenSet  # as simulate flies it: the law held over `every` RK4 steps
    rk4_in_stages: EigenSet | None  # R(h A_cl), only for the controller every step

    @property
    def sets(self) -> tuple[EigenSet, ...]:
        return tuple(s for s in (self.continuous, self.zoh, self.rk4, self.rk4_in_stages) if s is not None)

    @property
    def stable(self) -> bool:
        """The verdict for the loop as ``simulate`` flies it (RK4, the law held over its period)."""
        return self.rk4.stable and not self.linearization.trim.saturated


def controller_every(dt_s: float, controller_rate_hz: float) -> int:
    """Physics steps per controller sample, as ``simulate`` rounds it (rate 0: every step)."""
    return 1 if controller_rate_hz <= 0 else max(1, round(1.0 / (controller_rate_hz * dt_s)))


def analyse(model: Model, controller: Controller, sp: ControlSetpoint, *, dt_s: float = 1e-3,
            controller_rate_hz: float = 0.0, lin: Linearization | None = None) -> StabilityReport:
    """Linearise at ``sp`` (or reuse ``lin``) and compute the continuous, ZOH and RK4 eigenvalues."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    if not (math.isfinite(controller_rate_hz) and controller_rate_hz >= 0):
        raise ValueError(f"controller_rate_hz must be finite and >= 0 (0: every step), got {controller_rate_hz!r}")
    lin = lin or linearize(model, controller, sp)
    every = controller_every(dt_s, controller_rate_hz)
    period = every * dt_s
    cont_values, cont_vectors = np.linalg.eig(lin.a_cl)
    sets = (_eigen_set("continuous", lin.a_cl, False, 0.0, cont_values, cont_vectors),
            _eigen_set("ZOH", zoh_map(lin, period), True, period, cont_values, cont_vectors),
            _eigen_set("RK4", rk4_map(lin, dt_s, every), True, period, cont_values, cont_vectors))
    in_stages = None
    if every == 1:
        r, _ = _rk4_polys(lin.a_cl, dt_s)
        in_stages = _eigen_set("RK4, law in stages", r, True, dt_s, cont_values, cont_vectors)
    return StabilityReport(lin, dt_s, every, *sets, in_stages)
