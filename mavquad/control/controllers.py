"""Controllers: state + setpoint -> wrench demand (upward thrust N, body FRD moments N m) -> mixer.

``PaperPD``: the paper's eq. 8 PD on z and psi, with the position loop of its Fig. 4 (x, y
through theta_d, phi_d from the corrected eq. 6) and PD on theta, phi. It is written in the
paper's z-up frame (``mavquad.state.to_paper_frame``); the demand is J * u so that with the
``exact`` mixer Model 1 gets exactly the commanded angular accelerations.

``Cascade``: the Robotics Toolbox's cascade (sl_quadrotor.slx and RVC3 quadrotor.py), with
"D" gains as time constants inside the bracket, u = P (error - D rate), written with
physically signed moments (RTB-python's sign; MATLAB's mirrored sign is cancelled by its -P).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mavquad.control.mixer import Mixer, build_mixer
from mavquad.control.reference import Setpoint, wrap_pi
from mavquad.params import CascadeGains, ControllerParams, PaperPDGains, VehicleParams
from mavquad.state import FloatArray

__all__ = ["Cascade", "Controller", "PaperPD", "build_controller"]


class Controller(Protocol):
    """Anything that maps (state, setpoint) to signed rotor speeds; may hold no hidden state."""

    mixer: Mixer

    def demand(self, x: FloatArray, sp: Setpoint) -> tuple[FloatArray, float]:
        """Body moments (N m, FRD) and upward thrust (N) wanted now."""
        ...

    def __call__(self, x: FloatArray, sp: Setpoint) -> FloatArray:
        """Signed rotor speeds (rad/s)."""
        ...


def _euler_rates(x: FloatArray) -> tuple[float, float, float]:
    """Roll, pitch, yaw rates from the body rates of state ``x`` (NED convention)."""
    phi, the = x[3], x[4]
    p, q, r = x[9], x[10], x[11]
    sp, cp, ct = math.sin(phi), math.cos(phi), math.cos(the)
    dyaw = (sp * q + cp * r) / ct
    return p + math.sin(the) * dyaw, cp * q - sp * r, dyaw


class _Mixed:
    """Shared tail of every controller: demand -> mixer."""

    mixer: Mixer

    def demand(self, x: FloatArray, sp: Setpoint) -> tuple[FloatArray, float]:
        raise NotImplementedError

    def __call__(self, x: FloatArray, sp: Setpoint) -> FloatArray:
        moment, thrust = self.demand(x, sp)
        return self.mixer(moment, thrust)


@dataclass(frozen=True, slots=True)
class PaperPD(_Mixed):
    """The paper's PD (eq. 8, Fig. 4, corrected eq. 6)."""

    gains: PaperPDGains
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    gravity_m_s2: float
    mixer: Mixer

    def demand(self, x: FloatArray, sp: Setpoint) -> tuple[FloatArray, float]:
        k = self.gains
        # to the paper's z-up frame: (x, -y, -z), (phi, -theta, -psi)
        phi, the, psi = x[3], -x[4], -x[5]
        droll, dpitch_ned, dyaw_ned = _euler_rates(x)
        dthe, dpsi = -dpitch_ned, -dyaw_ned
        ex, ey, ez = sp.pos_ned[0] - x[0], -(sp.pos_ned[1] - x[1]), -(sp.pos_ned[2] - x[2])
        evx, evy, evz = sp.vel_ned[0] - x[6], -(sp.vel_ned[1] - x[7]), -(sp.vel_ned[2] - x[8])
        u1 = k.kp_z * ez + k.kd_z * evz + self.gravity_m_s2
        if k.tilt_compensation:
            u1 /= max(math.cos(the) * math.cos(phi), 0.5)
        u1 = max(u1, 0.1 * self.gravity_m_s2)  # eq. 6 divides by u1
        ax = k.kp_xy * ex + k.kd_xy * evx
        ay = k.kp_xy * ey + k.kd_xy * evy
        smax = math.sin(math.radians(k.max_tilt_deg))
        sp_, cp_ = math.sin(psi), math.cos(psi)
        phi_d = math.asin(min(max((ax * sp_ - ay * cp_) / u1, -smax), smax))
        the_d = math.asin(min(max((ax * cp_ + ay * sp_) / (u1 * math.cos(phi_d)), -smax), smax))
        u2 = k.kp_att * (the_d - the) - k.kd_att * dthe
        u3 = k.kp_att * (phi_d - phi) - k.kd_att * droll
        u4 = k.kp_yaw * wrap_pi(-sp.yaw_rad - psi) + k.kd_yaw * (-sp.yaw_rate_rad_s - dpsi)
        jx, jy, jz = self.inertia_kg_m2
        # back to FRD: roll moment as is, pitch and yaw flip sign
        return np.array([jx * u3, -jy * u2, -jz * u4]), self.mass_kg * u1


@dataclass(frozen=True, slots=True)
class Cascade(_Mixed):
    """The toolbox's cascade: x, y -> roll/pitch demand -> moments; z -> thrust; yaw."""

    gains: CascadeGains
    mixer: Mixer

    def demand(self, x: FloatArray, sp: Setpoint) -> tuple[FloatArray, float]:
        k = self.gains
        phi, the, psi = x[3], x[4], x[5]
        cs, ss = math.cos(psi), math.sin(psi)
        ex, ey = sp.pos_ned[0] - x[0], sp.pos_ned[1] - x[1]
        ebx, eby = cs * ex + ss * ey, -ss * ex + cs * ey
        # body-frame velocity R^T v
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(the), math.sin(the)
        vx, vy, vz = x[6], x[7], x[8]
        vbx = ct * cs * vx + ct * ss * vy - st * vz
        vby = (sf * st * cs - cf * ss) * vx + (sf * st * ss + cf * cs) * vy + sf * ct * vz
        vbz = (cf * st * cs + sf * ss) * vx + (cf * st * ss - sf * cs) * vy + cf * ct * vz
        roll_d = k.p_xy * (eby - k.d_xy * vby)
        pitch_d = -k.p_xy * (ebx - k.d_xy * vbx)
        droll, dpitch, dyaw = _euler_rates(x)
        tau_roll = k.p_att * (roll_d - phi - k.d_att * droll)
        tau_pitch = k.p_att * (pitch_d - the - k.d_att * dpitch)
        tau_yaw = k.p_yaw * (wrap_pi(sp.yaw_rad - psi) - k.d_yaw * dyaw)
        thrust = k.thrust_ff_n - k.p_z * (sp.pos_ned[2] - x[2] - k.d_z * vbz)
        return np.array([tau_roll, tau_pitch, tau_yaw]), thrust


def build_controller(params: ControllerParams, vehicle: VehicleParams) -> PaperPD | Cascade:
    """The controller of ``params`` with its mixer, for ``vehicle``."""
    mixer = build_mixer(params.mixer, vehicle, params.rotor_speed_min_rad_s, params.rotor_speed_max_rad_s)
    if params.kind == "paper_pd":
        assert params.paper_pd is not None
        return PaperPD(params.paper_pd, vehicle.mass_kg, vehicle.inertia_kg_m2, vehicle.gravity_m_s2, mixer)
    assert params.cascade is not None
    return Cascade(params.cascade, mixer)
