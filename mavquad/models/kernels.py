"""Compiled state derivatives of Model 1 and Model 2 and the fixed-step RK4 that integrates them.

Pure numerics: functions of (state, signed rotor speeds, plant vector) only, compiled with numba
so that one derivative costs a few hundred nanoseconds. The plant vector ``p`` is built once by
``mavquad.models.compile_plant``; its slots are the constants below. The layout of the state
is ``mavquad.state``. Equations and every correction of the paper are in docs/models.md.

The wind is the one slot group that changes during a flight: whoever runs the clock writes the air
velocity at the vehicle into ``p[WIND:WIND + 3]`` between calls (``mavquad.wind``; docs/realism.md).
Both models then see the air-relative velocity v - wind instead of v; with the slots at 0 every
result is bit for bit what it was in still air (v - 0.0 == v in IEEE arithmetic).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# plant-vector slots
G, MASS, JX, JY, JZ, B, KQ, RADIUS, GAMMA, TH0, TH1 = range(11)
KLIN = 11  # 3 slots: K1, K2, K3
KANG = 14  # 3 slots: K5 (roll), K4 (pitch), K6 (yaw)
POS = 17  # 12 slots: rotor hub positions, row-major (4, 3)
FLAP, GYRO, VREL_BODY = 29, 30, 31  # Model 2 switches (1.0 on, 0.0 off)
WIND = 32  # 3 slots: velocity of the air at the vehicle, world NED, m/s (where it blows TO); 0 = still air
BODY_DRAG = 35  # Model 2 frame drag 0.5 rho Cd A, kg/m: force -BODY_DRAG |v_air| v_air (0 = none, the toolbox)
N_PLANT = 36

MODEL_SIMPLE = 1
MODEL_FULL = 2


@njit(cache=True, inline="always")
def _euler_rates(phi: float, the: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates -> ZYX Euler rates (roll, pitch, yaw), the toolbox's inverse Wronskian."""
    sp, cp, ct, st = math.sin(phi), math.cos(phi), math.cos(the), math.sin(the)
    dyaw = (sp / ct) * q + (cp / ct) * r
    dpitch = (cp * ct / ct) * q + (-sp * ct / ct) * r
    droll = (ct / ct) * p + (sp * st / ct) * q + (cp * st / ct) * r
    return droll, dpitch, dyaw


@njit(cache=True, inline="always")
def _rotation(phi: float, the: float, psi: float) -> tuple[float, float, float, float, float, float, float, float,
                                                          float]:
    """R = Rz(psi) Ry(the) Rx(phi), body FRD -> world NED, row-major (r00, r01, ..., r22); no allocation."""
    cf, sf, ct, st, cs, ss = (math.cos(phi), math.sin(phi), math.cos(the), math.sin(the),
                              math.cos(psi), math.sin(psi))
    return (ct * cs, sf * st * cs - cf * ss, cf * st * cs + sf * ss,
            ct * ss, sf * st * ss + cf * cs, cf * st * ss - sf * cs,
            -st, sf * ct, cf * ct)


@njit(cache=True, inline="always")
def deriv_simple(x: np.ndarray, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Model 1: the paper's eq. 2 (errata corrected), thrust F = b w^2, drag torque k w|w|.

    The linear drag K1..K3 acts on the air-relative velocity v - wind (world frame). Its angular
    equations give Euler-angle accelerations (eta'' = M / J, the paper's small-angle model); they are
    mapped exactly onto body-rate derivatives, w' = W eta'' + W' eta'.
    """
    phi, the, psi = x[3], x[4], x[5]
    pr, qr, rr = x[9], x[10], x[11]
    thrust = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(4):
        f = p[B] * w[i] * w[i]
        thrust += f
        mx -= p[POS + 3 * i + 1] * f
        my += p[POS + 3 * i] * f
        mz += p[KQ] * w[i] * abs(w[i])
    droll, dpitch, dyaw = _euler_rates(phi, the, pr, qr, rr)
    ddroll = (mx - p[KANG] * droll) / p[JX]
    ddpitch = (my - p[KANG + 1] * dpitch) / p[JY]
    ddyaw = (mz - p[KANG + 2] * dyaw) / p[JZ]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(the), math.cos(the)
    r = _rotation(phi, the, psi)
    out = np.empty(12)
    out[0], out[1], out[2] = x[6], x[7], x[8]
    out[3], out[4], out[5] = droll, dpitch, dyaw
    out[6] = -thrust * r[2] / p[MASS] - p[KLIN] * (x[6] - p[WIND]) / p[MASS]
    out[7] = -thrust * r[5] / p[MASS] - p[KLIN + 1] * (x[7] - p[WIND + 1]) / p[MASS]
    out[8] = -thrust * r[8] / p[MASS] - p[KLIN + 2] * (x[8] - p[WIND + 2]) / p[MASS] + p[G]
    # w = W(eta) eta':  p = phi' - st psi',  q = cf theta' + sf ct psi',  r = -sf theta' + cf ct psi'
    out[9] = ddroll - st * ddyaw - ct * dpitch * dyaw
    out[10] = (cf * ddpitch + sf * ct * ddyaw
               - sf * droll * dpitch + cf * ct * droll * dyaw - sf * st * dpitch * dyaw)
    out[11] = (-sf * ddpitch + cf * ct * ddyaw
               - cf * droll * dpitch - sf * ct * droll * dyaw - cf * st * dpitch * dyaw)
    return out


@njit(cache=True, inline="always")
def deriv_full(x: np.ndarray, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Model 2: the Pounds/Corke quadrotor as Robotics Toolbox for Python's MultiRotor.deriv.

    Per rotor: hub air velocity, advance ratio, inflow, flapping a1s/b1s, tilted thrust, drag
    torque; rigid body with -w x Jw. Switches: FLAP (flapping), GYRO (-w x Jw), VREL_BODY (use
    R^T v, the physically consistent hub velocity, instead of the toolbox's world-frame v).
    The vehicle velocity v is the air-relative one, v - wind (world frame), wherever it enters;
    BODY_DRAG adds the frame drag -0.5 rho Cd A |v_air| v_air at the CoG (world frame, no moment).
    """
    phi, the, psi = x[3], x[4], x[5]
    o0, o1, o2 = x[9], x[10], x[11]
    r = _rotation(phi, the, psi)
    a0, a1, a2 = x[6] - p[WIND], x[7] - p[WIND + 1], x[8] - p[WIND + 2]  # air-relative velocity, world
    if p[VREL_BODY] != 0.0:
        v0 = r[0] * a0 + r[3] * a1 + r[6] * a2
        v1 = r[1] * a0 + r[4] * a1 + r[7] * a2
        v2 = r[2] * a0 + r[5] * a1 + r[8] * a2
    else:
        v0, v1, v2 = a0, a1, a2
    flap_slope = 8.0 / 3.0 * p[TH0] + 2.0 * p[TH1]
    fx = fy = fz = 0.0
    tx = ty = tz = 0.0
    for i in range(4):
        wi = abs(w[i])
        if wi == 0.0:
            continue  # the limit w -> 0: no thrust, no torque (the toolbox raises instead)
        dx, dy, dz = p[POS + 3 * i], p[POS + 3 * i + 1], p[POS + 3 * i + 2]
        a1s = 0.0
        b1s = 0.0
        if p[FLAP] != 0.0:
            vr0 = o1 * dz - o2 * dy + v0
            vr1 = o2 * dx - o0 * dz + v1
            vr2 = o0 * dy - o1 * dx + v2
            mu = math.sqrt(vr0**2 + vr1**2) / (wi * p[RADIUS])
            lc = vr2 / (wi * p[RADIUS])
            j = math.atan2(vr1, vr0)
            beta = (flap_slope * mu - 2 * lc * mu) / (1 - mu**2 / 2)
            a1s = math.cos(j) * beta - 16 / p[GAMMA] / wi * o1
            b1s = -math.sin(j) * beta - 16 / p[GAMMA] / wi * o0
        t = p[B] * w[i] ** 2
        t0 = t * (-math.cos(b1s) * math.sin(a1s))
        t1 = t * math.sin(b1s)
        t2 = t * (-math.cos(a1s) * math.cos(b1s))
        fx += t0
        fy += t1
        fz += t2
        # -(T x D) - Q  with  Q = -k w|w| e3
        tx -= t1 * dz - t2 * dy
        ty -= t2 * dx - t0 * dz
        tz -= t0 * dy - t1 * dx
        tz += p[KQ] * w[i] * wi
    if p[GYRO] != 0.0:
        h0, h1, h2 = p[JX] * o0, p[JY] * o1, p[JZ] * o2
        tx -= o1 * h2 - o2 * h1
        ty -= o2 * h0 - o0 * h2
        tz -= o0 * h1 - o1 * h0
    droll, dpitch, dyaw = _euler_rates(phi, the, o0, o1, o2)
    out = np.empty(12)
    out[0], out[1], out[2] = x[6], x[7], x[8]
    out[3], out[4], out[5] = droll, dpitch, dyaw
    out[6] = (r[0] * fx + r[1] * fy + r[2] * fz) / p[MASS]
    out[7] = (r[3] * fx + r[4] * fy + r[5] * fz) / p[MASS]
    out[8] = p[G] + (r[6] * fx + r[7] * fy + r[8] * fz) / p[MASS]
    if p[BODY_DRAG] != 0.0:
        c = p[BODY_DRAG] * math.sqrt(a0 * a0 + a1 * a1 + a2 * a2) / p[MASS]
        out[6] -= c * a0
        out[7] -= c * a1
        out[8] -= c * a2
    out[9] = tx / p[JX]
    out[10] = ty / p[JY]
    out[11] = tz / p[JZ]
    return out


@njit(cache=True, inline="always")
def deriv(kind: int, x: np.ndarray, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Dispatch to the model named by ``kind`` (MODEL_SIMPLE or MODEL_FULL)."""
    if kind == MODEL_SIMPLE:
        return deriv_simple(x, w, p)
    return deriv_full(x, w, p)


@njit(cache=True)
def rk4_step(kind: int, x: np.ndarray, w: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
    """One classical fourth-order Runge-Kutta step with rotor speeds held over the step.

    The stages are a loop around one derivative call, which numba inlines: the compiled step then
    shares the sines and cosines the rotation and the Euler rates both take, and holds each model's
    code once (fast to compile).
    """
    k = np.empty((4, 12))
    tmp = x.copy()
    for s in range(4):
        d = deriv(kind, tmp, w, p)
        for i in range(12):
            k[s, i] = d[i]
        if s < 3:
            c = 1.0 if s == 2 else 0.5  # k2, k3 at the half step, k4 at the full step
            for i in range(12):
                tmp[i] = x[i] + c * dt * d[i]
    for i in range(12):
        tmp[i] = x[i] + (dt / 6.0) * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    return tmp


# contact-vector slots for advance()
C_GROUND, C_MAX_IMPACT, C_COS_TOUCHDOWN, C_COS_TILT = range(4)
STATUS_OK, STATUS_IMPACT, STATUS_ATTITUDE, STATUS_DIVERGED = range(4)


@njit(cache=True)
def advance(kind: int, x: np.ndarray, w: np.ndarray, p: np.ndarray, dt: float, n: int,
            on_ground: bool, contact: np.ndarray) -> tuple[np.ndarray, int, int, bool]:
    """Up to ``n`` RK4 steps with rotor speeds held, ground contact and crash checks after each.

    Returns (state, steps taken, status, on_ground). Ground (NED z = 0): a step ending below it
    is a touchdown; a crash if descending faster than C_MAX_IMPACT or tilted beyond the
    touchdown limit (cosine C_COS_TOUCHDOWN), else the vehicle is put at rest, level, on the
    ground. In the air a tilt beyond C_COS_TILT is loss of control; a non-finite state divergence.
    """
    for i in range(n):
        xn = rk4_step(kind, x, w, p, dt)
        for k in range(12):
            if not math.isfinite(xn[k]):
                return xn, i + 1, STATUS_DIVERGED, on_ground
        cos_tilt = math.cos(xn[3]) * math.cos(xn[4])
        if contact[C_GROUND] != 0.0 and xn[2] > 0.0:
            if not on_ground and (xn[8] > contact[C_MAX_IMPACT] or cos_tilt < contact[C_COS_TOUCHDOWN]):
                return xn, i + 1, STATUS_IMPACT, on_ground
            xn[2] = 0.0
            xn[3] = 0.0
            xn[4] = 0.0
            for k in range(6, 12):
                xn[k] = 0.0
            on_ground = True
        else:
            on_ground = False
            if cos_tilt < contact[C_COS_TILT]:
                return xn, i + 1, STATUS_ATTITUDE, on_ground
        x = xn
    return x, n, STATUS_OK, on_ground
