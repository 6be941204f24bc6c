"""Compiled control laws: the paper's PD, the toolbox cascade and the mixer, as numba functions.

Pure numerics on flat arrays so that a controller sample costs about a microsecond; the
documented, typed front ends are ``mavquad.control.controllers`` and ``mavquad.control.mixer``.
Setpoint vector ``sp``: [n, e, d, vn, ve, vd, yaw, yaw_rate] (NED, rad).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mavquad.models.kernels import _euler_rates

# paper PD gain-vector slots
KP_Z, KD_Z, KP_XY, KD_XY, KP_ATT, KD_ATT, KP_YAW, KD_YAW, MAX_TILT_SIN, TILT_COMP = range(10)
# cascade gain-vector slots
T0, P_Z, D_Z, P_XY, D_XY, P_ATT, D_ATT, P_YAW, D_YAW = range(9)


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit(cache=True)
def euler_rates(x: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw rates from the body rates of state ``x``."""
    return _euler_rates(x[3], x[4], x[9], x[10], x[11])


@njit(cache=True)
def mix(inverse: np.ndarray, spins: np.ndarray, w2_min: float, w2_max: float,
        mx: float, my: float, mz: float, thrust: float) -> np.ndarray:
    """Invert the assumed allocation, clip w^2 per rotor, take the root, apply spin signs."""
    w = np.empty(4)
    for i in range(4):
        w2 = inverse[i, 0] * mx + inverse[i, 1] * my + inverse[i, 2] * mz + inverse[i, 3] * thrust
        w[i] = spins[i] * math.sqrt(min(max(w2, w2_min), w2_max))
    return w


@njit(cache=True)
def paper_pd(x: np.ndarray, sp: np.ndarray, k: np.ndarray, mass: float, jx: float, jy: float, jz: float,
             g: float) -> tuple[float, float, float, float]:
    """Eq. 8 + Fig. 4 + corrected eq. 6 in the paper's z-up frame; returns FRD moments and thrust."""
    phi, the, psi = x[3], -x[4], -x[5]
    droll, dpitch_ned, dyaw_ned = euler_rates(x)
    dthe, dpsi = -dpitch_ned, -dyaw_ned
    ex, ey, ez = sp[0] - x[0], -(sp[1] - x[1]), -(sp[2] - x[2])
    evx, evy, evz = sp[3] - x[6], -(sp[4] - x[7]), -(sp[5] - x[8])
    u1 = k[KP_Z] * ez + k[KD_Z] * evz + g
    if k[TILT_COMP] != 0.0:
        u1 /= max(math.cos(the) * math.cos(phi), 0.5)
    u1 = max(u1, 0.1 * g)  # eq. 6 divides by u1
    ax = k[KP_XY] * ex + k[KD_XY] * evx
    ay = k[KP_XY] * ey + k[KD_XY] * evy
    smax = k[MAX_TILT_SIN]
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    phi_d = math.asin(min(max((ax * s_psi - ay * c_psi) / u1, -smax), smax))
    the_d = math.asin(min(max((ax * c_psi + ay * s_psi) / (u1 * math.cos(phi_d)), -smax), smax))
    u2 = k[KP_ATT] * (the_d - the) - k[KD_ATT] * dthe
    u3 = k[KP_ATT] * (phi_d - phi) - k[KD_ATT] * droll
    u4 = k[KP_YAW] * wrap_pi(-sp[6] - psi) + k[KD_YAW] * (-sp[7] - dpsi)
    return jx * u3, -jy * u2, -jz * u4, mass * u1


@njit(cache=True)
def cascade(x: np.ndarray, sp: np.ndarray, k: np.ndarray) -> tuple[float, float, float, float]:
    """The toolbox cascade, u = P (error - D rate), physically signed; FRD moments and thrust."""
    phi, the, psi = x[3], x[4], x[5]
    cs, ss = math.cos(psi), math.sin(psi)
    ex, ey = sp[0] - x[0], sp[1] - x[1]
    ebx, eby = cs * ex + ss * ey, -ss * ex + cs * ey
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(the), math.sin(the)
    vx, vy, vz = x[6], x[7], x[8]
    vbx = ct * cs * vx + ct * ss * vy - st * vz
    vby = (sf * st * cs - cf * ss) * vx + (sf * st * ss + cf * cs) * vy + sf * ct * vz
    vbz = (cf * st * cs + sf * ss) * vx + (cf * st * ss - sf * cs) * vy + cf * ct * vz
    roll_d = k[P_XY] * (eby - k[D_XY] * vby)
    pitch_d = -k[P_XY] * (ebx - k[D_XY] * vbx)
    droll, dpitch, dyaw = euler_rates(x)
    tau_roll = k[P_ATT] * (roll_d - phi - k[D_ATT] * droll)
    tau_pitch = k[P_ATT] * (pitch_d - the - k[D_ATT] * dpitch)
    tau_yaw = k[P_YAW] * (wrap_pi(sp[6] - psi) - k[D_YAW] * dyaw)
    thrust = k[T0] - k[P_Z] * (sp[2] - x[2] - k[D_Z] * vbz)
    return tau_roll, tau_pitch, tau_yaw, thrust
