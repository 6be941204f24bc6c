"""Compiled control laws: the paper's PD, the toolbox cascade and the mixer, as numba functions.

Pure numerics on flat arrays so that a controller sample costs about a microsecond; the
documented, typed front ends are ``mavquad.control.controllers`` and ``mavquad.control.mixer``.
Each law is split into stages (position -> attitude and thrust, attitude -> moments, rate ->
moments); its entry point runs the stages that ``mode`` asks for, with setpoint vector ``sp``
and constant vector ``k`` (gains, vehicle constants and the mixer in one array, so that a
controller sample is one compiled call with few arguments to unbox):

=============  ====================================================================
SP_POSITION    [n, e, d, vn, ve, vd, yaw, yaw_rate, an, ae, ad] (NED, m, m/s, m/s^2, rad)
SP_ATTITUDE    [roll, pitch, yaw, p_ff, q_ff, r_ff, thrust] (ZYX rad, FRD rad/s, N up)
SP_RATE        [p, q, r, thrust] (FRD rad/s, N up)
=============  ====================================================================
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mavquad.models.kernels import _euler_rates

# paper PD constant-vector slots: its gains, the vehicle constants it uses (kg, kg m^2, m/s^2), its mixer
KP_Z, KD_Z, KP_XY, KD_XY, KP_ATT, KD_ATT, KP_YAW, KD_YAW, MAX_TILT_SIN, TILT_COMP = range(10)
PD_MASS, PD_JX, PD_JY, PD_JZ, PD_G, PD_MIXER = range(10, 16)
# cascade constant-vector slots: its gains, gravity (m/s^2), its mixer
T0, P_Z, D_Z, P_XY, D_XY, P_ATT, D_ATT, P_YAW, D_YAW, CASCADE_G, CASCADE_MIXER = range(11)
# a packed mixer: inverse allocation (4 x 4, row-major), spin signs (4), w2_min, w2_max
MIXER_SLOTS = 22
# what an entry point's setpoint vector holds
SP_POSITION, SP_ATTITUDE, SP_RATE = range(3)


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit(cache=True)
def euler_rates(x: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw rates from the body rates of state ``x``."""
    return _euler_rates(x[3], x[4], x[9], x[10], x[11])


@njit(cache=True)
def mix_packed(k: np.ndarray, at: int, mx: float, my: float, mz: float, thrust: float) -> np.ndarray:
    """Invert the assumed allocation, clip w^2 per rotor, take the root, apply spin signs.

    The mixer is packed in ``k[at:at + MIXER_SLOTS]`` and read in place (slicing it costs more
    than the mixing).
    """
    w = np.empty(4)
    for i in range(4):
        row = at + 4 * i
        w2 = k[row] * mx + k[row + 1] * my + k[row + 2] * mz + k[row + 3] * thrust
        w[i] = k[at + 16 + i] * math.sqrt(min(max(w2, k[at + 20]), k[at + 21]))
    return w


@njit(cache=True)
def mix(inverse: np.ndarray, spins: np.ndarray, w2_min: float, w2_max: float,
        mx: float, my: float, mz: float, thrust: float) -> np.ndarray:
    """``mix_packed`` with the mixer given as its parts: inverse (4 x 4), spins (4), w2 limits."""
    k = np.empty(MIXER_SLOTS)
    for i in range(4):
        for j in range(4):
            k[4 * i + j] = inverse[i, j]
        k[16 + i] = spins[i]
    k[20] = w2_min
    k[21] = w2_max
    return mix_packed(k, 0, mx, my, mz, thrust)


@njit(cache=True)
def pd_position(x: np.ndarray, sp: np.ndarray, k: np.ndarray) -> tuple[float, float, float]:
    """Paper PD position stage (Fig. 4 + corrected eq. 6, z-up): tilt demand phi_d, theta_d and u1 = T / m.

    The feed-forward acceleration adds to the PD's acceleration demand on each axis (z-up: a_up = -a_d).
    """
    g = k[PD_G]
    phi, the, psi = x[3], -x[4], -x[5]
    ex, ey, ez = sp[0] - x[0], -(sp[1] - x[1]), -(sp[2] - x[2])
    evx, evy, evz = sp[3] - x[6], -(sp[4] - x[7]), -(sp[5] - x[8])
    u1 = k[KP_Z] * ez + k[KD_Z] * evz + g - sp[10]
    if k[TILT_COMP] != 0.0:
        u1 /= max(math.cos(the) * math.cos(phi), 0.5)
    u1 = max(u1, 0.1 * g)  # eq. 6 divides by u1
    ax = k[KP_XY] * ex + k[KD_XY] * evx + sp[8]
    ay = k[KP_XY] * ey + k[KD_XY] * evy - sp[9]
    smax = k[MAX_TILT_SIN]
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    phi_d = math.asin(min(max((ax * s_psi - ay * c_psi) / u1, -smax), smax))
    the_d = math.asin(min(max((ax * c_psi + ay * s_psi) / (u1 * math.cos(phi_d)), -smax), smax))
    return phi_d, the_d, u1


@njit(cache=True)
def pd_attitude(x: np.ndarray, k: np.ndarray, phi_d: float, the_d: float, psi_d: float, dphi_d: float,
                dthe_d: float, dpsi_d: float) -> tuple[float, float, float]:
    """Paper PD attitude stage (eq. 8, z-up angles and Euler rates): u = kp (eta_d - eta) + kd (eta'_d - eta').

    Returns the FRD moments J u (the exact mixer then gives Model 1 exactly u as Euler acceleration).
    """
    phi, the, psi = x[3], -x[4], -x[5]
    droll, dpitch_ned, dyaw_ned = euler_rates(x)
    dthe, dpsi = -dpitch_ned, -dyaw_ned
    u2 = k[KP_ATT] * (the_d - the) + k[KD_ATT] * (dthe_d - dthe)
    u3 = k[KP_ATT] * (phi_d - phi) + k[KD_ATT] * (dphi_d - droll)
    u4 = k[KP_YAW] * wrap_pi(psi_d - psi) + k[KD_YAW] * (dpsi_d - dpsi)
    return k[PD_JX] * u3, -k[PD_JY] * u2, -k[PD_JZ] * u4


@njit(cache=True)
def pd_rate(x: np.ndarray, k: np.ndarray, p_d: float, q_d: float, r_d: float) -> tuple[float, float, float]:
    """Paper PD rate stage: the attitude law's damping alone, M = J kd (w_d - w) per FRD axis.

    Dropping the angle term of eq. 8 leaves u = kd (eta'_d - eta'), with eta' = w at level flight:
    a first-order rate loop, time constant 1 / kd (kd_att for roll and pitch, kd_yaw for yaw).
    """
    return (k[PD_JX] * k[KD_ATT] * (p_d - x[9]), k[PD_JY] * k[KD_ATT] * (q_d - x[10]),
            k[PD_JZ] * k[KD_YAW] * (r_d - x[11]))


@njit(cache=True)
def paper_pd(x: np.ndarray, mode: int, sp: np.ndarray, k: np.ndarray) -> tuple[float, float, float, float]:
    """The paper's PD towards setpoint vector ``sp`` of kind ``mode``; FRD moments and upward thrust."""
    if mode == SP_POSITION:
        phi_d, the_d, u1 = pd_position(x, sp, k)
        mx, my, mz = pd_attitude(x, k, phi_d, the_d, -sp[6], 0.0, 0.0, -sp[7])
        return mx, my, mz, k[PD_MASS] * u1
    if mode == SP_ATTITUDE:
        droll_d, dpitch_d, dyaw_d = _euler_rates(x[3], x[4], sp[3], sp[4], sp[5])
        mx, my, mz = pd_attitude(x, k, sp[0], -sp[1], -sp[2], droll_d, -dpitch_d, -dyaw_d)
        return mx, my, mz, sp[6]
    mx, my, mz = pd_rate(x, k, sp[0], sp[1], sp[2])
    return mx, my, mz, sp[3]


@njit(cache=True)
def paper_pd_rotors(x: np.ndarray, mode: int, sp: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``paper_pd`` then its mixer: signed rotor speeds in one compiled call per controller sample."""
    mx, my, mz, thrust = paper_pd(x, mode, sp, k)
    return mix_packed(k, PD_MIXER, mx, my, mz, thrust)


@njit(cache=True)
def cascade_position(x: np.ndarray, sp: np.ndarray, k: np.ndarray) -> tuple[float, float, float]:
    """Cascade position stage: roll*, pitch* (rad) and upward thrust (N).

    Feed-forward acceleration a (NED), as PX4's position controller maps it with its hover thrust
    (MPC_THR_HOVER): thrust T0 (1 - a_d / g), T0 being the cascade's own hover thrust; tilt
    a_By / g, -a_Bx / g with a_B = rot2(yaw)^T a, which is PX4's body_z = (-a_x, -a_y, g) / |.|
    to first order, as small-angle as the cascade's own rad-per-metre tilt law.
    """
    g = k[CASCADE_G]
    phi, the, psi = x[3], x[4], x[5]
    cs, ss = math.cos(psi), math.sin(psi)
    ex, ey = sp[0] - x[0], sp[1] - x[1]
    ebx, eby = cs * ex + ss * ey, -ss * ex + cs * ey
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(the), math.sin(the)
    vx, vy, vz = x[6], x[7], x[8]
    vbx = ct * cs * vx + ct * ss * vy - st * vz
    vby = (sf * st * cs - cf * ss) * vx + (sf * st * ss + cf * cs) * vy + sf * ct * vz
    vbz = (cf * st * cs + sf * ss) * vx + (cf * st * ss - sf * cs) * vy + cf * ct * vz
    roll_d = k[P_XY] * (eby - k[D_XY] * vby) + (-ss * sp[8] + cs * sp[9]) / g
    pitch_d = -k[P_XY] * (ebx - k[D_XY] * vbx) - (cs * sp[8] + ss * sp[9]) / g
    thrust = k[T0] * (1.0 - sp[10] / g) - k[P_Z] * (sp[2] - x[2] - k[D_Z] * vbz)
    return roll_d, pitch_d, thrust


@njit(cache=True)
def cascade_attitude(x: np.ndarray, k: np.ndarray, roll_d: float, pitch_d: float, yaw_d: float,
                     droll_d: float, dpitch_d: float, dyaw_d: float) -> tuple[float, float, float]:
    """Cascade attitude stage, tau = P (eta* - eta + D (eta'* - eta')) on ZYX angles; FRD moments (N m)."""
    phi, the, psi = x[3], x[4], x[5]
    droll, dpitch, dyaw = euler_rates(x)
    tau_roll = k[P_ATT] * (roll_d - phi + k[D_ATT] * (droll_d - droll))
    tau_pitch = k[P_ATT] * (pitch_d - the + k[D_ATT] * (dpitch_d - dpitch))
    tau_yaw = k[P_YAW] * (wrap_pi(yaw_d - psi) + k[D_YAW] * (dyaw_d - dyaw))
    return tau_roll, tau_pitch, tau_yaw


@njit(cache=True)
def cascade_rate(x: np.ndarray, k: np.ndarray, p_d: float, q_d: float, r_d: float) -> tuple[float, float, float]:
    """Cascade rate stage: the attitude law's inner loop, tau = P D (w_d - w) per FRD axis.

    tau = P (e - D eta') = P D (e / D - eta'): an angle loop of gain 1 / D (1/s) feeding a rate loop
    of gain P D (N m s/rad), with eta' = w at level flight. P_att D_att for roll and pitch,
    P_yaw D_yaw for yaw; time constant J / (P D).
    """
    pd_att = k[P_ATT] * k[D_ATT]
    return pd_att * (p_d - x[9]), pd_att * (q_d - x[10]), k[P_YAW] * k[D_YAW] * (r_d - x[11])


@njit(cache=True)
def cascade(x: np.ndarray, mode: int, sp: np.ndarray, k: np.ndarray) -> tuple[float, float, float, float]:
    """The toolbox cascade towards setpoint vector ``sp`` of kind ``mode``; FRD moments and upward thrust.

    Physically signed moments (RTB-python's sign). The position path feeds no yaw rate forward, as
    the toolbox's law (its yaw loop damps the yaw rate towards zero).
    """
    if mode == SP_POSITION:
        roll_d, pitch_d, thrust = cascade_position(x, sp, k)
        tx, ty, tz = cascade_attitude(x, k, roll_d, pitch_d, sp[6], 0.0, 0.0, 0.0)
        return tx, ty, tz, thrust
    if mode == SP_ATTITUDE:
        droll_d, dpitch_d, dyaw_d = _euler_rates(x[3], x[4], sp[3], sp[4], sp[5])
        tx, ty, tz = cascade_attitude(x, k, sp[0], sp[1], sp[2], droll_d, dpitch_d, dyaw_d)
        return tx, ty, tz, sp[6]
    tx, ty, tz = cascade_rate(x, k, sp[0], sp[1], sp[2])
    return tx, ty, tz, sp[3]


@njit(cache=True)
def cascade_rotors(x: np.ndarray, mode: int, sp: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``cascade`` then its mixer: signed rotor speeds in one compiled call per controller sample."""
    mx, my, mz, thrust = cascade(x, mode, sp, k)
    return mix_packed(k, CASCADE_MIXER, mx, my, mz, thrust)
