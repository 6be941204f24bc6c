"""A compiled error-state Kalman filter (ESKF): IMU prediction, GPS, baro and magnetometer updates.

The formulation is Solà's "Quaternion kinematics for the error-state Kalman filter" (2017), in the
spirit of PX4's EKF2: a nominal state integrated with the IMU and an error state whose covariance
``P`` the filter carries.

- Nominal ``x`` (17): position NED (m), velocity NED (m/s), attitude quaternion body FRD -> NED
  (Hamilton, w x y z), gyro bias (rad/s) and accelerometer bias (m/s^2) in body FRD, baro bias (m).
- Error (16): dp, dv, dtheta (a *local* rotation: q_true = q * exp(dtheta), rad), dbg, dba, dbb.
- Prediction: one IMU sample (body rates rad/s, specific force m/s^2, body FRD) held over ``dt``;
  the specific force is rotated with the mid-interval attitude (second order in the rotation).
  F is applied blockwise (no dense matrix products); process noise as PX4: (sigma dt)^2 per step.
- Updates: scalar, sequential, Joseph form written out for one scalar measurement (O(n^2), exactly
  symmetric); each vector measurement is gated first with its prior innovations (a component
  outside its gate rejects the whole vector, as EKF2), then its axes are fused one after the other,
  the error injected after each. The attitude reset Jacobian is taken as the identity (PX4, Solà 7.2).
- GPS: position and velocity; GPS height is the height reference (EKF2_HGT_REF = GNSS, PX4's default).
- Baro: measures height down + baro bias, z = offset - alt; the offset is the first sample after a
  reset plus the estimated height, so the bias starts at 0 with the variance (and the correlation
  with the height) that choice implies. The bias state absorbs baro drift against GPS height.
- Magnetometer: 3-axis fusion of the body field against a known NED field (the field of
  ``mavquad.sensors``), which observes yaw and, weakly, tilt.

Everything numeric runs in numba functions on one preallocated buffer (x and P are views of it): a
predict or an update costs a few microseconds. :class:`Estimator` is the thin Python front end
(health, outputs). Frames as ``mavquad.state``; Euler angles ZYX.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import astuple, dataclass

import numpy as np
from numba import njit

from mavquad.state import FloatArray

__all__ = ["PX4_PARAMS", "Estimator", "EstimatorHealth", "EstimatorParams", "InnovationRatios", "align_euler"]

N_NOMINAL = 17
N_ERROR = 16
# nominal slots in x; position and velocity sit at the same indices in the error state
POS, VEL, QUAT, BG, BA, BB = 0, 3, 6, 10, 13, 16
# error slots
D_POS, D_VEL, D_ATT, D_BG, D_BA, D_BB = 0, 3, 6, 9, 12, 15
# the one buffer the kernels work on: x, P, two matrix and one vector scratch, constants, timers
_NN = N_ERROR * N_ERROR
B_X, B_P = 0, N_NOMINAL
B_M1, B_M2, B_S = B_P + _NN, B_P + 2 * _NN, B_P + 3 * _NN
B_K = B_S + 80  # constants (K_ slots)
B_T = B_K + 22  # the filter's time: the sum of the predicted intervals, s
B_GPS_S = B_T + 1  # time of the last GPS velocity or horizontal position fusion
B_BARO_OFFSET = B_T + 2  # baro altitude of height 0 (NaN: take it from the next sample)
B_RATIO = B_T + 3  # the last innovation test ratio of each group (R_ slots)
B_REJECT = B_RATIO + 5  # start of each group's current run of gate rejections (NaN: none)
B_N = B_REJECT + 5
K_GYR, K_ACC, K_GYR_B, K_ACC_B, K_G, K_GYR_B_LIM, K_ACC_B_LIM, K_BARO_B = range(8)
K_VAR_GPS_H, K_VAR_GPS_D, K_VAR_GPS_V, K_VAR_BARO, K_VAR_MAG = range(8, 13)  # variance floors
K_GATE_GPS_P, K_GATE_GPS_V, K_GATE_BARO, K_GATE_MAG = range(13, 17)
K_MAX_POS_VAR, K_MAX_VEL_VAR, K_MAX_ATT_VAR, K_NOAID_TOUT, K_REJECT_TOUT = range(17, 22)  # health limits
R_VEL, R_HPOS, R_VPOS, R_BARO, R_MAG = range(5)
_GROUPS = ("GPS velocity", "GPS horizontal position", "GPS height", "baro height", "magnetometer")
_CAUSES = ("", "position covariance beyond its bound", "velocity covariance beyond its bound",
           "attitude covariance beyond its bound")
STATE, BARO, MAG = 0, 1, 2  # measurement kinds: state slots (position, velocity), baro height, body field

OK, REFUSED, NON_FINITE = 0, -1, -2  # kernel return codes (fusions: >= 0 is the bitmask of fused groups)
MAX_DT_S = 1.0  # a longer IMU interval is refused: it is not one IMU sample


@dataclass(frozen=True, slots=True, kw_only=True)
class EstimatorParams:
    """Noise, gates and limits; PX4 EKF2's parameters and defaults where they map (units in the names).

    The process noises act as in EKF2: each prediction adds the variance (sigma dt)^2, so the IMU noises
    are the standard deviation of one IMU sample and the bias noises grow a bias by sigma sqrt(dt T) in
    T seconds at prediction interval dt. The measurement noises are floors under the variances the
    caller passes. Bias noises, bias limits and initial bias uncertainties may be 0 (learning off).
    """

    gyr_noise_rad_s: float = 0.015  # EKF2_GYR_NOISE: rate gyro noise for covariance prediction
    acc_noise_m_s2: float = 0.35  # EKF2_ACC_NOISE: accelerometer noise for covariance prediction
    gyr_b_noise_rad_s2: float = 0.001  # EKF2_GYR_B_NOISE: process noise of the gyro bias
    acc_b_noise_m_s3: float = 0.003  # EKF2_ACC_B_NOISE: process noise of the accelerometer bias
    gps_p_noise_m: float = 0.5  # EKF2_GPS_P_NOISE: GPS position noise floor (vertical: 1.5 times it)
    gps_v_noise_m_s: float = 0.3  # EKF2_GPS_V_NOISE: GPS velocity noise floor
    baro_noise_m: float = 3.5  # EKF2_BARO_NOISE: baro height noise floor
    mag_noise_gauss: float = 0.05  # EKF2_MAG_NOISE: magnetometer noise floor, per axis
    gps_p_gate_sd: float = 5.0  # EKF2_GPS_P_GATE: GPS horizontal position gate, standard deviations
    gps_v_gate_sd: float = 5.0  # EKF2_GPS_V_GATE: GPS velocity gate
    baro_gate_sd: float = 5.0  # EKF2_BARO_GATE: baro and GPS height gate
    mag_gate_sd: float = 3.0  # EKF2_MAG_GATE: magnetometer gate, per axis
    angerr_init_rad: float = 0.1  # EKF2_ANGERR_INIT: 1-sigma attitude uncertainty after a reset
    gbias_init_rad_s: float = 0.1  # EKF2_GBIAS_INIT: 1-sigma gyro switch-on bias
    abias_init_m_s2: float = 0.2  # EKF2_ABIAS_INIT: 1-sigma accelerometer switch-on bias
    gyr_b_lim_rad_s: float = 0.15  # EKF2_GYR_B_LIM: the gyro bias states are clipped to +- this
    abl_lim_m_s2: float = 0.4  # EKF2_ABL_LIM: the accelerometer bias states are clipped to +- this
    baro_b_noise_m_s: float = 0.1  # baro bias process noise, (sigma dt)^2 per step as the EKF2 bias noises;
    # no EKF2 parameter maps (PX4 learns the baro bias in a separate height-bias filter)
    noaid_tout_s: float = 5.0  # EKF2_NOAID_TOUT (PX4: 5e6 us): no GPS fused this long -> no_gps
    reject_tout_s: float = 5.0  # a sensor rejected by its gate this long without a pass -> diverged
    max_pos_std_m: float = 1.0e3  # a position standard deviation beyond this -> diverged
    max_vel_std_m_s: float = 1.0e2  # a velocity standard deviation beyond this -> diverged
    max_att_std_rad: float = 1.0  # an attitude standard deviation beyond this -> diverged
    gravity_m_s2: float = 9.80665  # the gravity of the world the IMU flies in (the model's)

    def __post_init__(self) -> None:
        for name, value in zip(self.__dataclass_fields__, astuple(self), strict=True):
            low_ok = value >= 0.0 if name in _MAY_BE_ZERO else value > 0.0
            if not (math.isfinite(value) and low_ok):
                bound = ">= 0" if name in _MAY_BE_ZERO else "> 0"
                raise ValueError(f"EstimatorParams.{name} must be finite and {bound}, got {value!r}")


_MAY_BE_ZERO = frozenset({"gyr_b_noise_rad_s2", "acc_b_noise_m_s3", "baro_b_noise_m_s", "gyr_b_lim_rad_s",
                          "abl_lim_m_s2", "gbias_init_rad_s", "abias_init_m_s2"})


# PX4 parameter name -> EstimatorParams field, same unit (for the parameter protocol; EKF2_NOAID_TOUT is in us)
PX4_PARAMS: dict[str, str] = {
    "EKF2_GYR_NOISE": "gyr_noise_rad_s", "EKF2_ACC_NOISE": "acc_noise_m_s2",
    "EKF2_GYR_B_NOISE": "gyr_b_noise_rad_s2", "EKF2_ACC_B_NOISE": "acc_b_noise_m_s3",
    "EKF2_GPS_P_NOISE": "gps_p_noise_m", "EKF2_GPS_V_NOISE": "gps_v_noise_m_s", "EKF2_BARO_NOISE": "baro_noise_m",
    "EKF2_MAG_NOISE": "mag_noise_gauss", "EKF2_GPS_P_GATE": "gps_p_gate_sd", "EKF2_GPS_V_GATE": "gps_v_gate_sd",
    "EKF2_BARO_GATE": "baro_gate_sd", "EKF2_MAG_GATE": "mag_gate_sd", "EKF2_ANGERR_INIT": "angerr_init_rad",
    "EKF2_GBIAS_INIT": "gbias_init_rad_s", "EKF2_ABIAS_INIT": "abias_init_m_s2", "EKF2_GYR_B_LIM": "gyr_b_lim_rad_s",
    "EKF2_ABL_LIM": "abl_lim_m_s2",
}


@dataclass(frozen=True, slots=True)
class InnovationRatios:
    """|innovation| / (gate * sqrt(innovation variance)) of the last sample, max over its axes (ESTIMATOR_STATUS).

    Above 1 the sample was rejected. ``pos_vert`` is the larger of the GPS-height and baro ratios.
    """

    vel: float
    pos_horiz: float
    pos_vert: float
    mag: float


@dataclass(frozen=True, slots=True)
class EstimatorHealth:
    """What the estimate may be used for; ``reason`` says why it is not healthy ("" when it is)."""

    healthy: bool
    diverged: bool  # non-finite input or state, covariance beyond its bound, or a sensor rejected persistently
    no_gps: bool  # no GPS fused for longer than EKF2_NOAID_TOUT: the horizontal position is not valid
    reason: str


# ------------------------------------------------------------------------------------------ kernels
@njit(cache=True, inline="always")
def _quat_mul(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float,
              bz: float) -> tuple[float, float, float, float]:
    """Hamilton product a * b."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True, inline="always")
def _rotvec_quat(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """exp(r): the unit quaternion of the rotation vector r (rad)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), s * rx, s * ry, s * rz


@njit(cache=True, inline="always")
def _rot(out: np.ndarray, at: int, w: float, x: float, y: float, z: float) -> None:
    """Row-major rotation matrix of the unit quaternion (w, x, y, z) into out[at:at + 9]."""
    out[at + 0] = 1.0 - 2.0 * (y * y + z * z)
    out[at + 1] = 2.0 * (x * y - w * z)
    out[at + 2] = 2.0 * (x * z + w * y)
    out[at + 3] = 2.0 * (x * y + w * z)
    out[at + 4] = 1.0 - 2.0 * (x * x + z * z)
    out[at + 5] = 2.0 * (y * z - w * x)
    out[at + 6] = 2.0 * (x * z - w * y)
    out[at + 7] = 2.0 * (y * z + w * x)
    out[at + 8] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True, inline="always")
def _inject_rotation(x: np.ndarray, rx: float, ry: float, rz: float) -> None:
    """q <- normalise(q * exp(r)): a body-frame rotation r (rad) applied to the attitude in x."""
    dw, dx, dy, dz = _rotvec_quat(rx, ry, rz)
    nw, nx, ny, nz = _quat_mul(x[QUAT], x[QUAT + 1], x[QUAT + 2], x[QUAT + 3], dw, dx, dy, dz)
    norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    x[QUAT], x[QUAT + 1], x[QUAT + 2], x[QUAT + 3] = nw / norm, nx / norm, ny / norm, nz / norm


@njit(cache=True, inline="always")
def _views(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """x, P, the two matrix scratches, the vector scratch and the constants, as views of ``buf``."""
    return (buf[B_X:B_X + N_NOMINAL], buf[B_P:B_P + N_ERROR * N_ERROR].reshape((N_ERROR, N_ERROR)),
            buf[B_M1:B_M1 + N_ERROR * N_ERROR].reshape((N_ERROR, N_ERROR)),
            buf[B_M2:B_M2 + N_ERROR * N_ERROR].reshape((N_ERROR, N_ERROR)), buf[B_S:B_K], buf[B_K:B_T])


@njit(cache=True)
def _finite(x: np.ndarray, p: np.ndarray) -> bool:
    """Every state and covariance element finite, no negative variance."""
    for i in range(N_NOMINAL):
        if not math.isfinite(x[i]):
            return False
    for i in range(N_ERROR):
        for j in range(N_ERROR):
            if not math.isfinite(p[i, j]):
                return False
        if p[i, i] < 0.0:
            return False
    return True


# vector-scratch slots of the prediction: R (mid-interval), A = -R [f]x dt, C = exp(w dt)^T, the new nominal state
_S_R, _S_A, _S_C, _S_X = 0, 9, 18, 27


@njit(cache=True)
def _f_left(m: np.ndarray, out: np.ndarray, s: np.ndarray, dt: float) -> None:
    """out = F m for the ESKF transition F: the identity but for the blocks ``_predict`` puts in s."""
    for j in range(N_ERROR):
        for i in range(3):
            a, r, c = _S_A + 3 * i, _S_R + 3 * i, _S_C + 3 * i
            out[i, j] = m[i, j] + dt * m[3 + i, j]
            out[3 + i, j] = (m[3 + i, j] + s[a] * m[6, j] + s[a + 1] * m[7, j] + s[a + 2] * m[8, j]
                             - dt * (s[r] * m[12, j] + s[r + 1] * m[13, j] + s[r + 2] * m[14, j]))
            out[6 + i, j] = s[c] * m[6, j] + s[c + 1] * m[7, j] + s[c + 2] * m[8, j] - dt * m[9 + i, j]
        for i in range(9, N_ERROR):
            out[i, j] = m[i, j]


@njit("int64(float64[::1], float64, float64, float64, float64, float64, float64, float64)", cache=True)
def _predict(buf: np.ndarray, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> int:
    """Propagate x and P over one IMU sample held for ``dt``; refuse non-finite input; commit only a finite result."""
    if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz) and math.isfinite(ax)
            and math.isfinite(ay) and math.isfinite(az) and math.isfinite(dt) and 0.0 < dt <= MAX_DT_S):
        return REFUSED
    x, p, m1, m2, s, k = _views(buf)
    wx, wy, wz = gx - x[BG], gy - x[BG + 1], gz - x[BG + 2]
    fx, fy, fz = ax - x[BA], ay - x[BA + 1], az - x[BA + 2]
    qw, qx, qy, qz = x[QUAT], x[QUAT + 1], x[QUAT + 2], x[QUAT + 3]
    hw, hx, hy, hz = _rotvec_quat(0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt)
    mw, mx, my, mz = _quat_mul(qw, qx, qy, qz, hw, hx, hy, hz)  # the mid-interval attitude
    _rot(s, _S_R, mw, mx, my, mz)
    r = s[_S_R:_S_R + 9]
    an = r[0] * fx + r[1] * fy + r[2] * fz
    ae = r[3] * fx + r[4] * fy + r[5] * fz
    ad = r[6] * fx + r[7] * fy + r[8] * fz + k[K_G]
    xn = s[_S_X:_S_X + N_NOMINAL]
    xn[:] = x
    xn[POS] += dt * (x[VEL] + 0.5 * dt * an)
    xn[POS + 1] += dt * (x[VEL + 1] + 0.5 * dt * ae)
    xn[POS + 2] += dt * (x[VEL + 2] + 0.5 * dt * ad)
    xn[VEL] += dt * an
    xn[VEL + 1] += dt * ae
    xn[VEL + 2] += dt * ad
    _inject_rotation(xn, wx * dt, wy * dt, wz * dt)
    for i in range(3):  # A = -R [f]x dt: velocity error <- attitude error
        s[_S_A + 3 * i] = -dt * (r[3 * i + 1] * fz - r[3 * i + 2] * fy)
        s[_S_A + 3 * i + 1] = -dt * (r[3 * i + 2] * fx - r[3 * i] * fz)
        s[_S_A + 3 * i + 2] = -dt * (r[3 * i] * fy - r[3 * i + 1] * fx)
    dw, dx, dy, dz = _rotvec_quat(wx * dt, wy * dt, wz * dt)
    _rot(s, _S_C, dw, -dx, -dy, -dz)  # C = exp(w dt)^T, the rotation of the conjugate
    _f_left(p, m1, s, dt)
    for i in range(N_ERROR):
        for j in range(N_ERROR):
            m2[i, j] = m1[j, i]
    _f_left(m2, m1, s, dt)  # F (F P)^T = F P F^T
    qv, qa = (k[K_ACC] * dt) ** 2, (k[K_GYR] * dt) ** 2
    qbg, qba = (k[K_GYR_B] * dt) ** 2, (k[K_ACC_B] * dt) ** 2
    m1[D_BB, D_BB] += (k[K_BARO_B] * dt) ** 2
    for i in range(3):
        m1[D_VEL + i, D_VEL + i] += qv
        m1[D_ATT + i, D_ATT + i] += qa
        m1[D_BG + i, D_BG + i] += qbg
        m1[D_BA + i, D_BA + i] += qba
    for i in range(N_ERROR):
        for j in range(i + 1, N_ERROR):
            v = 0.5 * (m1[i, j] + m1[j, i])
            m1[i, j] = v
            m1[j, i] = v
    if not _finite(xn, m1):
        return NON_FINITE
    x[:] = xn
    p[:, :] = m1
    buf[B_T] += dt
    return OK


# vector-scratch slots of the updates: the row h, P h, the gain, the state backup
_S_H, _S_PH, _S_KG, _S_XB = 9, 9 + N_ERROR, 9 + 2 * N_ERROR, 9 + 3 * N_ERROR


@njit(cache=True)
def _update(x: np.ndarray, p: np.ndarray, s: np.ndarray, k: np.ndarray, innov: float, r: float) -> None:
    """One scalar measurement with row h (in s): Joseph-form covariance update, then error injection.

    P' = (I - K h) P (I - K h)^T + r K K^T, written out for a scalar: P - K PH^T - PH K^T + S K K^T.
    """
    h, ph, kg = s[_S_H:_S_H + N_ERROR], s[_S_PH:_S_PH + N_ERROR], s[_S_KG:_S_KG + N_ERROR]
    for i in range(N_ERROR):
        acc = 0.0
        for j in range(N_ERROR):
            acc += p[i, j] * h[j]
        ph[i] = acc
    var = r
    for i in range(N_ERROR):
        var += h[i] * ph[i]
    for i in range(N_ERROR):
        kg[i] = ph[i] / var
    for i in range(N_ERROR):
        for j in range(i, N_ERROR):
            v = p[i, j] - kg[i] * ph[j] - ph[i] * kg[j] + var * kg[i] * kg[j]
            p[i, j] = v
            p[j, i] = v
    glim, alim = k[K_GYR_B_LIM], k[K_ACC_B_LIM]
    for i in range(3):
        x[POS + i] += kg[D_POS + i] * innov
        x[VEL + i] += kg[D_VEL + i] * innov
        x[BG + i] = min(glim, max(-glim, x[BG + i] + kg[D_BG + i] * innov))  # EKF2_GYR_B_LIM
        x[BA + i] = min(alim, max(-alim, x[BA + i] + kg[D_BA + i] * innov))  # EKF2_ABL_LIM
    x[BB] += kg[D_BB] * innov
    _inject_rotation(x, kg[D_ATT] * innov, kg[D_ATT + 1] * innov, kg[D_ATT + 2] * innov)


@njit(cache=True)
def _predicted(x: np.ndarray, s: np.ndarray, kind: int, first: int, axis: int, mn0: float, mn1: float,
               mn2: float) -> float:
    """The predicted measurement and its row h (into s): state slot first + axis, or body-field axis.

    Body field b = R^T m_ned; with q_true = q exp(dtheta), b_true = b + [b]x dtheta, so h = [b]x on dtheta.
    """
    h = s[_S_H:_S_H + N_ERROR]
    h[:] = 0.0
    if kind == STATE:
        h[first + axis] = 1.0
        return x[first + axis]
    if kind == BARO:
        h[D_POS + 2] = 1.0
        h[D_BB] = 1.0
        return x[POS + 2] + x[BB]
    _rot(s, 0, x[QUAT], x[QUAT + 1], x[QUAT + 2], x[QUAT + 3])
    b0 = s[0] * mn0 + s[3] * mn1 + s[6] * mn2
    b1 = s[1] * mn0 + s[4] * mn1 + s[7] * mn2
    b2 = s[2] * mn0 + s[5] * mn1 + s[8] * mn2
    if axis == 0:
        h[D_ATT + 1], h[D_ATT + 2] = -b2, b1
        return b0
    if axis == 1:
        h[D_ATT], h[D_ATT + 2] = b2, -b0
        return b1
    h[D_ATT], h[D_ATT + 1] = -b1, b0
    return b2


@njit(cache=True)
def _fuse_group(buf: np.ndarray, group: int, kind: int, first: int, n: int, z0: float, z1: float, z2: float,
                r0: float, r1: float, r2: float, gate: float, mn0: float, mn1: float, mn2: float) -> int:
    """Gate the n-vector z (variances r) with its prior innovations, then fuse it axis by axis.

    The test ratio (max over the axes of |innovation| / (gate sqrt(innovation variance))) and the
    rejection timer of ``group`` are kept in buf. Returns 1 fused, 0 rejected, NON_FINITE undone.
    """
    x, p, _, m2, s, k = _views(buf)
    h = s[_S_H:_S_H + N_ERROR]
    ratio = 0.0
    for axis in range(n):
        z = z0 if axis == 0 else (z1 if axis == 1 else z2)
        r = r0 if axis == 0 else (r1 if axis == 1 else r2)
        innov = z - _predicted(x, s, kind, first, axis, mn0, mn1, mn2)
        var = r
        for i in range(N_ERROR):
            if h[i] != 0.0:
                for j in range(N_ERROR):
                    var += h[i] * p[i, j] * h[j]
        ratio = max(ratio, abs(innov) / (gate * math.sqrt(var)))
    buf[B_RATIO + group] = ratio
    if not ratio <= 1.0:
        if math.isnan(buf[B_REJECT + group]):
            buf[B_REJECT + group] = buf[B_T]
        return 0
    buf[B_REJECT + group] = math.nan
    xb = s[_S_XB:_S_XB + N_NOMINAL]
    xb[:] = x
    m2[:, :] = p
    for axis in range(n):
        z = z0 if axis == 0 else (z1 if axis == 1 else z2)
        r = r0 if axis == 0 else (r1 if axis == 1 else r2)
        _update(x, p, s, k, z - _predicted(x, s, kind, first, axis, mn0, mn1, mn2), r)
    if not _finite(x, p):
        x[:] = xb
        p[:, :] = m2
        return NON_FINITE
    return 1


@njit(cache=True, inline="always")
def _all_finite(a: float, b: float, c: float, d: float, e: float, f: float) -> bool:
    return (math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d) and math.isfinite(e)
            and math.isfinite(f))


@njit(cache=True, inline="always")
def _all_positive(a: float, b: float, c: float) -> bool:
    return a > 0.0 and b > 0.0 and c > 0.0 and math.isfinite(a) and math.isfinite(b) and math.isfinite(c)


@njit("int64(float64[::1], float64, float64, float64, float64, float64, float64, float64, float64, float64, "
      "float64, float64, float64)", cache=True)
def _fuse_gps(buf: np.ndarray, pn: float, pe: float, pd: float, vn: float, ve: float, vd: float, pvn: float,
              pve: float, pvd: float, vvn: float, vve: float, vvd: float) -> int:
    """GPS velocity, horizontal position, height: bitmask of the fused groups (1, 2, 4), or REFUSED / NON_FINITE."""
    if not (_all_finite(pn, pe, pd, vn, ve, vd) and _all_positive(pvn, pve, pvd) and _all_positive(vvn, vve, vvd)):
        return REFUSED
    k = buf[B_K:B_T]
    fv = k[K_VAR_GPS_V]
    fused = _fuse_group(buf, R_VEL, STATE, VEL, 3, vn, ve, vd, max(vvn, fv), max(vve, fv), max(vvd, fv),
                        k[K_GATE_GPS_V], 0.0, 0.0, 0.0)
    if fused < 0:
        return fused
    fh = k[K_VAR_GPS_H]
    hpos = _fuse_group(buf, R_HPOS, STATE, POS, 2, pn, pe, 0.0, max(pvn, fh), max(pve, fh), 1.0,
                       k[K_GATE_GPS_P], 0.0, 0.0, 0.0)
    if hpos < 0:
        return hpos
    vpos = _fuse_group(buf, R_VPOS, STATE, POS + 2, 1, pd, 0.0, 0.0, max(pvd, k[K_VAR_GPS_D]), 1.0, 1.0,
                       k[K_GATE_BARO], 0.0, 0.0, 0.0)
    if vpos < 0:
        return vpos
    if fused or hpos:
        buf[B_GPS_S] = buf[B_T]
    return fused | (hpos << 1) | (vpos << 2)


@njit(cache=True)
def _align_baro(buf: np.ndarray, alt: float, r: float) -> None:
    """Offset = alt + the estimated height down, so the baro bias b = noise - (height error): var P_dd + r."""
    x, p, _, _, _, _ = _views(buf)
    buf[B_BARO_OFFSET] = alt + x[POS + 2]
    x[BB] = 0.0
    for j in range(N_ERROR):
        p[D_BB, j] = -p[D_POS + 2, j]
        p[j, D_BB] = p[D_BB, j]
    p[D_BB, D_BB] = p[D_POS + 2, D_POS + 2] + r


@njit("int64(float64[::1], float64, float64)", cache=True)
def _fuse_baro(buf: np.ndarray, alt: float, var: float) -> int:
    """Baro altitude: 1 fused (or offset aligned, the first sample after a reset), 0 rejected, REFUSED, NON_FINITE."""
    if not (math.isfinite(alt) and _all_positive(var, 1.0, 1.0)):
        return REFUSED
    if math.isnan(buf[B_BARO_OFFSET]):
        _align_baro(buf, alt, max(var, buf[B_K + K_VAR_BARO]))
        return 1
    k = buf[B_K:B_T]
    return _fuse_group(buf, R_BARO, BARO, 0, 1, buf[B_BARO_OFFSET] - alt, 0.0, 0.0,
                       max(var, k[K_VAR_BARO]), 1.0, 1.0, k[K_GATE_BARO], 0.0, 0.0, 0.0)


@njit("int64(float64[::1], float64, float64, float64, float64, float64, float64, float64)", cache=True)
def _fuse_mag(buf: np.ndarray, b0: float, b1: float, b2: float, mn0: float, mn1: float, mn2: float,
              var: float) -> int:
    """Body field against the NED field: 1 fused, 0 rejected, REFUSED, NON_FINITE."""
    if not (_all_finite(b0, b1, b2, mn0, mn1, mn2) and _all_positive(var, 1.0, 1.0)
            and mn0 * mn0 + mn1 * mn1 + mn2 * mn2 > 0.0):
        return REFUSED
    k = buf[B_K:B_T]
    r = max(var, k[K_VAR_MAG])
    return _fuse_group(buf, R_MAG, MAG, 0, 3, b0, b1, b2, r, r, r, k[K_GATE_MAG], mn0, mn1, mn2)


@njit("UniTuple(float64, 3)(float64[::1])", cache=True)
def _euler(buf: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of the attitude quaternion."""
    w, a, b, c = buf[B_X + QUAT], buf[B_X + QUAT + 1], buf[B_X + QUAT + 2], buf[B_X + QUAT + 3]
    return (math.atan2(2.0 * (w * a + b * c), 1.0 - 2.0 * (a * a + b * b)),
            math.asin(min(1.0, max(-1.0, 2.0 * (w * b - c * a)))),
            math.atan2(2.0 * (w * c + a * b), 1.0 - 2.0 * (b * b + c * c)))


@njit("UniTuple(float64, 3)(float64[::1])", cache=True)
def _euler_variance(buf: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw variances: diag(E P_att E^T), E the body-rate -> Euler-rate matrix (d euler = E d theta)."""
    roll, pitch, _ = _euler(buf)
    sr, cr, tp, cp = math.sin(roll), math.cos(roll), math.tan(pitch), math.cos(pitch)
    p = buf[B_P:B_P + _NN].reshape((N_ERROR, N_ERROR))
    e = ((1.0, sr * tp, cr * tp), (0.0, cr, -sr), (0.0, sr / cp, cr / cp))
    out = [0.0, 0.0, 0.0]
    for r in range(3):
        acc = 0.0
        for i in range(3):
            for j in range(3):
                acc += e[r][i] * p[D_ATT + i, D_ATT + j] * e[r][j]
        out[r] = acc
    return out[0], out[1], out[2]


NO_GPS = 16  # status bit; below it the divergence cause: 1..3 covariance (pos, vel, att), 4 + group rejected


@njit("int64(float64[::1])", cache=True)
def _status(buf: np.ndarray) -> int:
    """The health code of the filter (NO_GPS bit, divergence cause); the fault latch is the front end's."""
    k = buf[B_K:B_T]
    t = buf[B_T]
    code = NO_GPS if t - buf[B_GPS_S] > k[K_NOAID_TOUT] else 0
    for cause in range(3):  # error slots 0-2 position, 3-5 velocity, 6-8 attitude
        for i in range(3):
            if buf[B_P + (3 * cause + i) * (N_ERROR + 1)] > k[K_MAX_POS_VAR + cause]:
                return code | (1 + cause)
    for group in range(5):
        if t - buf[B_REJECT + group] > k[K_REJECT_TOUT]:  # NaN (not rejecting) compares False
            return code | (4 + group)
    return code


def euler_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The quaternion of ZYX Euler angles: q = qz(yaw) * qy(pitch) * qx(roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr)


def align_euler(accel_body: Sequence[float], mag_body: Sequence[float],
                mag_ned: Sequence[float]) -> tuple[float, float, float]:
    """Static alignment: roll and pitch from the specific force at rest, yaw from the tilt-compensated field.

    At rest f = R^T (0, 0, -g); the field in the heading frame, Ry(pitch) Rx(roll) m_body, is the NED field
    turned by -yaw, so yaw = atan2(-m_y, m_x) + the declination of ``mag_ned``.
    """
    fx, fy, fz = (float(v) for v in accel_body)
    roll = math.atan2(-fy, -fz)
    pitch = math.atan2(fx, math.hypot(fy, fz))
    bx, by, bz = (float(v) for v in mag_body)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    hy = cr * by - sr * bz
    hx = cp * bx + sp * (sr * by + cr * bz)
    yaw = math.atan2(-hy, hx) + math.atan2(float(mag_ned[1]), float(mag_ned[0]))
    return roll, pitch, math.atan2(math.sin(yaw), math.cos(yaw))


# ------------------------------------------------------------------------------------------ front end
class Estimator:
    """The ESKF with its buffer, sensor timers and health; feed it IMU samples and aiding measurements.

    ``predict`` returns False when it refused its input (non-finite, dt outside (0, MAX_DT_S]); that
    latches ``health.diverged`` until ``reset``: the inertial solution then misses an interval.
    A ``fuse_*`` call returns True when the sample was fused, False when it was refused (non-finite
    input or a variance not > 0: dropped, counted in ``refused_inputs``) or rejected by its gate.
    Measurement variances below the PX4 noise parameters are raised to them (PX4's floors). The
    state and covariance are never left non-finite: an operation that would do so is undone.
    """

    def __init__(self, params: EstimatorParams | None = None) -> None:
        self.params = pr = params or EstimatorParams()
        self._buf = np.zeros(B_N)
        self.x = self._buf[B_X:B_X + N_NOMINAL]  # nominal state (views of the buffer)
        self.P = self._buf[B_P:B_P + N_ERROR * N_ERROR].reshape(N_ERROR, N_ERROR)  # error covariance
        self._buf[B_K:B_T] = (
            pr.gyr_noise_rad_s, pr.acc_noise_m_s2, pr.gyr_b_noise_rad_s2, pr.acc_b_noise_m_s3, pr.gravity_m_s2,
            pr.gyr_b_lim_rad_s, pr.abl_lim_m_s2, pr.baro_b_noise_m_s,
            pr.gps_p_noise_m ** 2, (1.5 * pr.gps_p_noise_m) ** 2, pr.gps_v_noise_m_s ** 2, pr.baro_noise_m ** 2,
            pr.mag_noise_gauss ** 2, pr.gps_p_gate_sd, pr.gps_v_gate_sd, pr.baro_gate_sd, pr.mag_gate_sd,
            pr.max_pos_std_m ** 2, pr.max_vel_std_m_s ** 2, pr.max_att_std_rad ** 2, pr.noaid_tout_s, pr.reject_tout_s)
        self._gyro = (0.0, 0.0, 0.0)
        self._fault = ""
        self.refused_inputs = 0
        self.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def reset(self, pos_ned: Sequence[float], vel_ned: Sequence[float], euler: Sequence[float]) -> None:
        """Restart from this state with zero biases and the initial covariance of the parameters.

        Initial standard deviations: EKF2_GPS_P_NOISE, EKF2_GPS_V_NOISE, EKF2_ANGERR_INIT,
        EKF2_GBIAS_INIT, EKF2_ABIAS_INIT. The baro offset is taken again from the next sample.
        """
        pr, buf = self.params, self._buf
        state = np.array([*pos_ned, *vel_ned, *euler_quat(*(float(e) for e in euler))], dtype=float)
        if state.shape != (10,) or not np.isfinite(state).all():
            raise ValueError(f"reset needs finite 3-vectors, got {pos_ned!r}, {vel_ned!r}, {euler!r}")
        self.x[:] = 0.0
        self.x[:QUAT + 4] = state
        self.P[:, :] = 0.0
        for first, std in ((D_POS, pr.gps_p_noise_m), (D_VEL, pr.gps_v_noise_m_s), (D_ATT, pr.angerr_init_rad),
                           (D_BG, pr.gbias_init_rad_s), (D_BA, pr.abias_init_m_s2)):
            for i in range(3):
                self.P[first + i, first + i] = std * std
        buf[B_GPS_S] = -math.inf
        buf[B_BARO_OFFSET] = math.nan
        buf[B_RATIO:B_RATIO + 5] = 0.0
        buf[B_REJECT:B_REJECT + 5] = math.nan
        self._fault = ""

    # ---------------------------------------------------------------- inputs
    def predict(self, gyro: Sequence[float], accel: Sequence[float], dt: float) -> bool:
        """One IMU sample (body rates rad/s, specific force m/s^2, body FRD) held over ``dt`` s."""
        gx, gy, gz = gyro
        ax, ay, az = accel
        code = _predict(self._buf, gx, gy, gz, ax, ay, az, dt)
        if code == OK:
            self._gyro = (float(gx), float(gy), float(gz))
            return True
        if code == REFUSED:
            self.refused_inputs += 1
        self._fault = "non-finite IMU input" if code == REFUSED else "non-finite state after a prediction"
        return False

    def fuse_gps(self, pos_ned: Sequence[float], vel_ned: Sequence[float], pos_var: Sequence[float],
                 vel_var: Sequence[float]) -> bool:
        """GPS position and velocity (NED, m and m/s) with per-axis variances (m^2, m^2/s^2); True if all fused.

        Velocity (EKF2_GPS_V_GATE), horizontal position (EKF2_GPS_P_GATE) and height (EKF2_BARO_GATE,
        which PX4 applies to GPS height too) are gated separately. Floors: EKF2_GPS_V_NOISE^2,
        EKF2_GPS_P_NOISE^2 horizontally and (1.5 EKF2_GPS_P_NOISE)^2 vertically, as PX4.
        """
        pn, pe, pd = pos_ned
        vn, ve, vd = vel_ned
        pvn, pve, pvd = pos_var
        vvn, vve, vvd = vel_var
        return self._result(_fuse_gps(self._buf, pn, pe, pd, vn, ve, vd, pvn, pve, pvd, vvn, vve, vvd), 7)

    def fuse_baro(self, alt_m: float, var: float) -> bool:
        """Barometric altitude (m, any datum) with its variance (m^2, floor EKF2_BARO_NOISE^2).

        Height down = offset - alt; the first sample after a reset sets the offset to the estimate.
        """
        return self._result(_fuse_baro(self._buf, alt_m, var), 1)

    def fuse_mag(self, mag_body: Sequence[float], mag_ned: Sequence[float], var: float) -> bool:
        """Body field (gauss, FRD) against the Earth field ``mag_ned`` (gauss, NED); per-axis variance (gauss^2,
        floor EKF2_MAG_NOISE^2); the three axes are gated together (EKF2_MAG_GATE)."""
        b0, b1, b2 = mag_body
        m0, m1, m2 = mag_ned
        return self._result(_fuse_mag(self._buf, b0, b1, b2, m0, m1, m2, var), 1)

    def _result(self, code: int, all_fused: int) -> bool:
        if code == REFUSED:
            self.refused_inputs += 1
        elif code == NON_FINITE:
            self._fault = "non-finite state after a fusion"
        return code == all_fused

    # ---------------------------------------------------------------- outputs
    @property
    def t_s(self) -> float:
        """The filter's time: the sum of the predicted intervals (s)."""
        return float(self._buf[B_T])

    @property
    def position_ned(self) -> FloatArray:
        return self.x[POS:POS + 3].copy()

    @property
    def velocity_ned(self) -> FloatArray:
        return self.x[VEL:VEL + 3].copy()

    @property
    def quaternion(self) -> FloatArray:
        """Attitude, body FRD -> NED, (w, x, y, z)."""
        return self.x[QUAT:QUAT + 4].copy()

    @property
    def euler(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (rad, ZYX), as ``mavquad.state``."""
        return _euler(self._buf)

    @property
    def body_rates(self) -> tuple[float, float, float]:
        """The last gyro sample minus the gyro bias estimate (rad/s, FRD)."""
        g, b = self._gyro, self.x
        return g[0] - float(b[BG]), g[1] - float(b[BG + 1]), g[2] - float(b[BG + 2])

    @property
    def gyro_bias(self) -> FloatArray:
        return self.x[BG:BG + 3].copy()

    @property
    def accel_bias(self) -> FloatArray:
        return self.x[BA:BA + 3].copy()

    @property
    def position_variance(self) -> FloatArray:
        """N, E, D variances (m^2)."""
        return self.P.diagonal()[D_POS:D_POS + 3].copy()

    @property
    def velocity_variance(self) -> FloatArray:
        """N, E, D variances (m^2/s^2)."""
        return self.P.diagonal()[D_VEL:D_VEL + 3].copy()

    @property
    def attitude_variance(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw variances (rad^2): the local attitude error mapped to Euler angles."""
        return _euler_variance(self._buf)

    @property
    def ratios(self) -> InnovationRatios:
        r = self._buf[B_RATIO:B_RATIO + 5]
        return InnovationRatios(float(r[R_VEL]), float(r[R_HPOS]), float(max(r[R_VPOS], r[R_BARO])), float(r[R_MAG]))

    @property
    def health(self) -> EstimatorHealth:
        """Diverged or GPS-less is not healthy; ``reason`` gives the cause (divergence first)."""
        code = _status(self._buf)
        no_gps = bool(code & NO_GPS)
        cause = code & (NO_GPS - 1)
        if self._fault:
            reason = self._fault
        elif cause:
            reason = _CAUSES[cause] if cause < 4 else (
                f"{_GROUPS[cause - 4]} rejected by its gate for more than {self.params.reject_tout_s:g} s")
        elif no_gps:
            reason = ("no GPS fused yet" if self._buf[B_GPS_S] == -math.inf
                      else "no GPS fused for longer than EKF2_NOAID_TOUT")
            return EstimatorHealth(False, False, True, reason)
        else:
            return EstimatorHealth(True, False, False, "")
        return EstimatorHealth(False, True, no_gps, reason)
