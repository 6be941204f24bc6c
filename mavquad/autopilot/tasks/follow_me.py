"""Follow-me (PX4's AUTO.FOLLOW_TARGET): keep a distance, angle and height to a moving target.

The MAVLink layer pushes each valid FOLLOW_TARGET into ``ap.target_in`` as a :class:`Target` (local
NED, velocity when known). As PX4's FlightTaskAutoFollowTarget and its TargetEstimator:

- **Estimate**: an alpha-beta-gamma filter (position, velocity, acceleration) predicted every tick
  and corrected by the messages, positions at most every 0.5 s and velocities every 0.1 s, its
  gains from ``FLW_TGT_RS`` (0 very responsive, 1 very smooth). 3 s without a message: the target
  is *lost*; its estimate stops where it is (velocity and acceleration zeroed) and the vehicle holds
  at its follow point around it, still in follow-me, until messages come back (PX4).
- **Smoothing**: a second-order filter (1 rad/s, damping 0.707) on the estimate's position with
  its velocity as feed-forward gives the target the vehicle follows.
- **Geometry**: the vehicle sits ``FLW_TGT_DST`` metres from the target horizontally, at the angle
  ``FLW_TGT_FA`` from the target's course (0 in front, clockwise, 180 behind; the course is kept
  while the target moves slower than 1 m/s), swinging round at most at ``FLW_TGT_MAX_VEL``
  (PX4 limits the swing's acceleration to 2 m/s^2), ``FLW_TGT_HT`` above home
  (``FLW_TGT_ALT_M`` 0 and 1: flat ground, 1 is the same as 0 here) or above the target (2).
  Farther than 3 m from that height it only climbs or descends (PX4's vertical-first rule, which
  also makes it take off when entered armed on the ground). It faces the target (from 1 m away).
- **Setpoint**: the desired position, the target's velocity plus the swing's as feed-forward and
  their accelerations, through :class:`~mavquad.autopilot.tasks.tracking.SetpointTracker` so
  that nothing jumps (``MPC_XY_VEL_MAX``, ``MPC_ACC_HOR``, ``MPC_Z_VEL_MAX_UP/DN``).

Entered by DO_SET_MODE when armed, with or without a target: without one it holds (PX4), on the
ground it stays on the ground, and the first target makes it take off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.modes import Mode, Outcome, denied
from mavquad.autopilot.navigator import Limits
from mavquad.autopilot.tasks.tracking import (
    ZERO,
    Pacer,
    SetpointTracker,
    TrackLimits,
    correction_speed,
    turn_towards,
)
from mavquad.control.reference import Setpoint

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot

__all__ = ["FollowMeTask", "Target", "TargetEstimator", "follow_me"]

Vec3 = tuple[float, float, float]

LOST_S = 3.0  # PX4 GPS_MESSAGE_STALE_TIMEOUT_MS: no message this long, the target is lost
POS_FUSION_S, VEL_FUSION_S = 0.5, 0.1  # PX4's least time between two position / velocity fusions
ACC_MAX_M_S2 = 20.0  # PX4 ACCELERATION_SATURATION of the estimate
FILTER_W_RAD_S, FILTER_ZETA = 1.0, 0.7071  # PX4 TARGET_POS_VEL_FILTER_NATURAL_FREQUENCY / _DAMPING_RATIO
COURSE_MIN_M_S = 1.0  # PX4 TARGET_SPEED_DEADZONE_FOR_ORIENTATION_TRACKING
SWING_ACC_M_S2 = 2.0  # PX4 ORBIT_TRAJECTORY_MAX_ACCELERATION (tangential, round the target)
VERTICAL_FIRST_M = 3.0  # PX4 ALT_ACCEPTANCE_THRESHOLD
FACE_MIN_M = 1.0  # PX4 MINIMUM_DISTANCE_TO_TARGET_FOR_YAW_CONTROL
ALT_MODE_TRACK_TARGET = 2  # FLW_TGT_ALT_M: follow the target's altitude
PRESS_DOWN_M = 1.0  # on the ground without a target the setpoint is this far below it (as the navigator lands)


@dataclass(frozen=True, slots=True)
class Target:
    """One FOLLOW_TARGET in local NED (m, m/s); ``vel_ned`` None when the message gave none."""

    pos_ned: Vec3
    vel_ned: Vec3 | None = None


def follow_me(ap: Autopilot) -> FollowMeTask | Outcome:
    """The TASKS factory: follow-me needs an armed vehicle (PX4: the mode prevents arming)."""
    if not ap.armed:
        return denied("Follow-me denied: disarmed")
    return FollowMeTask(ap)


def _gains(responsiveness: float) -> tuple[float, float, float, float, float]:
    """PX4's alpha-beta-gamma gains (G_p, H_p, K_p, G_v, H_v) for FLW_TGT_RS (clamped to 0.1..1)."""
    beta = max(0.1, min(1.0, responsiveness)) ** (1.0 / 3.0)
    beta_v = 0.9 * beta
    return (1.0 - beta ** 3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta), 0.5 * (1.0 - beta) ** 3,
            1.0 - beta_v * beta_v, (1.0 - beta_v) ** 2)


class TargetEstimator:
    """The target's position, velocity and acceleration (NED) from the messages in ``ap.target_in``."""

    def __init__(self) -> None:
        self.valid = False
        self.pos: Vec3 = ZERO
        self.vel: Vec3 = ZERO
        self.acc: Vec3 = ZERO
        self._seen_s = -math.inf  # arrival time of the newest message used
        self._pos_fused_s = self._vel_fused_s = -math.inf
        self._last_pos: Vec3 = ZERO
        self._last_vel: Vec3 | None = None
        self._rs = math.nan
        self._g = _gains(0.1)

    def lost(self, t_s: float) -> bool:
        return t_s - self._seen_s >= LOST_S

    def update(self, ap: Autopilot, dt: float) -> None:
        """Predict ``dt`` ahead, fuse a new message if one came, stop the estimate once the target is lost."""
        t = ap.t_s
        if self.valid:
            (px, py, pz), (vx, vy, vz), (ax, ay, az) = self.pos, self.vel, self.acc
            h = 0.5 * dt * dt
            self.pos = (px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h)
            self.vel = (vx + ax * dt, vy + ay * dt, vz + az * dt)
        stream = ap.target_in
        if stream.t_s > self._seen_s and isinstance(stream.value, Target) and t - stream.t_s < LOST_S:
            self._seen_s = stream.t_s
            self._fuse(stream.value, stream.t_s, ap.values["FLW_TGT_RS"])
        if self.valid and self.lost(t):
            self.vel = self.acc = ZERO

    def _fuse(self, m: Target, t: float, responsiveness: float) -> None:
        if responsiveness != self._rs:
            self._rs, self._g = responsiveness, _gains(responsiveness)
        if not self.valid:
            self.valid = True
            self.pos, self.vel, self.acc = m.pos_ned, m.vel_ned or ZERO, ZERO
            self._last_pos, self._last_vel = m.pos_ned, m.vel_ned
            self._pos_fused_s = self._vel_fused_s = t
            return
        gp, hp, kp, gv, hv = self._g
        since = t - self._pos_fused_s
        if since > POS_FUSION_S and (m.pos_ned != self._last_pos or since > 2 * POS_FUSION_S):
            self._pos_fused_s, self._last_pos = t, m.pos_ned
            d = _sub(m.pos_ned, self.pos)
            self.pos, self.vel = _step(self.pos, gp, d), _step(self.vel, hp / since, d)
            self.acc = _step(self.acc, 2.0 * kp / (since * since), d)
        since = t - self._vel_fused_s
        v = m.vel_ned
        if v is not None and since > VEL_FUSION_S and (v != self._last_vel or since > 2 * VEL_FUSION_S):
            self._vel_fused_s, self._last_vel = t, v
            d = _sub(v, self.vel)
            self.vel, self.acc = _step(self.vel, gv, d), _step(self.acc, hv / since, d)
        a = math.sqrt(self.acc[0] ** 2 + self.acc[1] ** 2 + self.acc[2] ** 2)
        if a > ACC_MAX_M_S2:
            self.acc = _step(ZERO, ACC_MAX_M_S2 / a, self.acc)


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _step(a: Vec3, k: float, d: Vec3) -> Vec3:
    """a + k d."""
    return (a[0] + k * d[0], a[1] + k * d[1], a[2] + k * d[2])


class FollowMeTask:
    """The follow-me flight task; ``estimator`` and ``course`` say what it makes of the target."""

    mode = Mode.FOLLOW_ME

    def __init__(self, ap: Autopilot) -> None:
        x = ap.x
        self.tracker = SetpointTracker((x[0], x[1], x[2]), (x[6], x[7], x[8]))
        self.yaw = float(x[5])
        self.estimator = TargetEstimator()
        self._filtered = False
        self._fp: Vec3 = ZERO  # filtered target position, velocity, acceleration
        self._fv: Vec3 = ZERO
        self._fa: Vec3 = ZERO
        self.course = 0.0  # PX4 starts from North
        self._angle = math.nan  # orbit angle: from the target to the vehicle, from North towards East
        self._rate = 0.0  # its rate, rad/s
        self._limits: Limits | None = None
        self._lim = TrackLimits(0.0, 0.0, 0.0, 0.0)
        self._pacer = Pacer()
        self._sp = Setpoint(self.tracker.pos, self.tracker.vel, self.yaw)

    def update(self, ap: Autopilot, dt_s: float) -> Setpoint:
        """The setpoint, recomputed at 50 Hz (:class:`~mavquad.autopilot.tasks.tracking.Pacer`)."""
        dt_s = self._pacer.step(dt_s)
        if not dt_s:
            return self._sp
        self._sp = self._compute(ap, dt_s)
        return self._sp

    def _compute(self, ap: Autopilot, dt_s: float) -> Setpoint:
        """Advance estimate, filter, swing and tracker by ``dt_s`` and return the setpoint."""
        lim = ap.limits()
        if lim is not self._limits:
            self._limits = lim
            self._lim = TrackLimits(ap.values["MPC_XY_VEL_MAX"], lim.up_m_s, lim.down_m_s, lim.accel_m_s2)
        est, tr, x = self.estimator, self.tracker, ap.x
        est.update(ap, dt_s)
        yaw = self.yaw
        if not est.valid:  # no target yet: brake and hold (PX4); on the ground, stay there
            if not ap.in_air:
                tr.reset((x[0], x[1], x[2]))
                return Setpoint((x[0], x[1], PRESS_DOWN_M), yaw_rad=yaw)
            tr.update(tr.pos, ZERO, ZERO, self._lim, dt_s)
            return Setpoint(tr.pos, tr.vel, yaw, 0.0, tr.acc)
        self._smooth(est, dt_s)
        v = ap.values
        (tn, te, td), (tvn, tve, tvd), (tan, tae, tad) = self._fp, self._fv, self._fa
        if int(v["FLW_TGT_ALT_M"]) != ALT_MODE_TRACK_TARGET:
            td = tvd = tad = 0.0  # height above home (flat ground: terrain mode is the same)
        down, dist = td - v["FLW_TGT_HT"], v["FLW_TGT_DST"]
        if abs(down - x[2]) < VERTICAL_FIRST_M:
            if math.isnan(self._angle):  # start from where the vehicle is seen from the target
                self._angle = math.atan2(x[1] - te, x[0] - tn)
            w, a_t = self._swing(math.radians(v["FLW_TGT_FA"]), dist, v["FLW_TGT_MAX_VEL"], dt_s)
            c, s = math.cos(self._angle), math.sin(self._angle)
            r_w, a_c = dist * w, dist * w * w
            tr.update((tn + dist * c, te + dist * s, down), (tvn - r_w * s, tve + r_w * c, tvd),
                      (tan - a_c * c - a_t * dist * s, tae - a_c * s + a_t * dist * c, tad), self._lim, dt_s)
        else:  # reach the follow height first, holding horizontally
            tr.update((tr.pos[0], tr.pos[1], down), ZERO, ZERO, self._lim, dt_s)
        dn, de = tn - x[0], te - x[1]
        target = math.atan2(de, dn) if dn * dn + de * de > FACE_MIN_M * FACE_MIN_M else yaw
        self.yaw = turn_towards(yaw, target, lim.yaw_rate_rad_s * dt_s)
        return Setpoint(tr.pos, tr.vel, self.yaw, math.remainder(self.yaw - yaw, 2 * math.pi) / dt_s, tr.acc)

    def _smooth(self, est: TargetEstimator, dt: float) -> None:
        """Second-order filter on the estimate (position input, velocity feed-forward); updates the course."""
        if not self._filtered:
            self._filtered, self._fp, self._fv, self._fa = True, est.pos, est.vel, ZERO
        w2, k = FILTER_W_RAD_S * FILTER_W_RAD_S, 2.0 * FILTER_ZETA * FILTER_W_RAD_S
        (pn, pe, pd), (vn, ve, vd) = self._fp, self._fv
        (en, ee, ed), (un, ue, ud) = est.pos, est.vel
        an, ae, ad = w2 * (en - pn) + k * (un - vn), w2 * (ee - pe) + k * (ue - ve), w2 * (ed - pd) + k * (ud - vd)
        vn, ve, vd = vn + an * dt, ve + ae * dt, vd + ad * dt
        self._fp, self._fv, self._fa = (pn + vn * dt, pe + ve * dt, pd + vd * dt), (vn, ve, vd), (an, ae, ad)
        if vn * vn + ve * ve >= COURSE_MIN_M_S ** 2 and un * un + ue * ue >= COURSE_MIN_M_S ** 2:
            self.course = math.atan2(ve, vn)

    def _swing(self, follow_angle: float, dist: float, max_vel: float, dt: float) -> tuple[float, float]:
        """Turn the orbit angle towards course + follow angle, its rate at most ``max_vel / dist`` and its
        acceleration at most ``SWING_ACC_M_S2 / dist``; returns the rate and angular acceleration."""
        err = math.remainder(self.course + follow_angle - self._angle, 2 * math.pi)
        acc = SWING_ACC_M_S2 / dist
        want = math.copysign(min(max_vel / dist, correction_speed(abs(err), acc)), err)
        dw = max(-acc * dt, min(acc * dt, want - self._rate))
        self._rate += dw
        self._angle = math.remainder(self._angle + self._rate * dt, 2 * math.pi)
        return self._rate, dw / dt

    def input_lost(self, ap: Autopilot) -> tuple[Mode, str] | None:
        """Never leaves the mode: a lost target is held around (PX4)."""
        return None
