"""Controllers: state + setpoint -> wrench demand (upward thrust N, body FRD moments N m) -> mixer.

A setpoint is a position (``Setpoint``: the whole cascade runs), an attitude with thrust
(``AttitudeSetpoint``: attitude loop only) or body rates with thrust (``RateSetpoint``: rate loop
only), as PX4's position, attitude and rate controllers take them; docs/control.md has the laws.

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
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mavquad.control import kernels as ck
from mavquad.control.mixer import Mixer, build_mixer
from mavquad.control.reference import AttitudeSetpoint, ControlSetpoint, RateSetpoint, Setpoint
from mavquad.params import CascadeGains, ControllerParams, PaperPDGains, VehicleParams
from mavquad.state import FloatArray

__all__ = ["SETPOINT_SLOTS", "Cascade", "Controller", "PaperPD", "build_controller", "setpoint_into"]

SETPOINT_SLOTS = 11  # the longest setpoint vector (SP_POSITION)


class Controller(Protocol):
    """Anything that maps (state, setpoint) to signed rotor speeds; may hold no hidden state."""

    @property
    def mixer(self) -> Mixer: ...

    def demand(self, x: FloatArray, sp: ControlSetpoint) -> tuple[FloatArray, float]:
        """Body moments (N m, FRD) and upward thrust (N) wanted now."""
        ...

    def __call__(self, x: FloatArray, sp: ControlSetpoint) -> FloatArray:
        """Signed rotor speeds (rad/s)."""
        ...


def setpoint_into(sp: ControlSetpoint, out: FloatArray) -> int:
    """Write ``sp`` into ``out`` (at least ``SETPOINT_SLOTS`` long) in the kernels' layout; returns its mode."""
    if isinstance(sp, Setpoint):
        out[:SETPOINT_SLOTS] = (*sp.pos_ned, *sp.vel_ned, sp.yaw_rad, sp.yaw_rate_rad_s, *sp.acc_ned)
        return ck.SP_POSITION
    if isinstance(sp, AttitudeSetpoint):
        out[:7] = (sp.roll_rad, sp.pitch_rad, sp.yaw_rad, *sp.rate_frd, sp.thrust_n)
        return ck.SP_ATTITUDE
    if isinstance(sp, RateSetpoint):
        out[:4] = (*sp.rate_frd, sp.thrust_n)
        return ck.SP_RATE
    raise TypeError(f"not a control setpoint: {type(sp).__name__}")


def _sp_vector(sp: ControlSetpoint) -> tuple[int, FloatArray]:
    """The kernels' mode and setpoint vector for ``sp`` (layouts in ``control.kernels``)."""
    vector = np.zeros(SETPOINT_SLOTS)
    return setpoint_into(sp, vector), vector


def _mixer_slots(m: Mixer) -> list[float]:
    """``m`` packed as the kernels' constant vectors hold it (``control.kernels.MIXER_SLOTS``)."""
    return [*m.inverse.ravel(), *m.spins, m.w2_min, m.w2_max]


class _Mixed:
    """Shared front of every controller: setpoint dispatch, then its compiled law (``_law``: the demand;
    ``_law_mixed``: the law and its mixer, one call) on its constant vector ``_k``."""

    mixer: Mixer
    _k: FloatArray

    @staticmethod
    def _law(x: FloatArray, mode: int, sp: FloatArray, k: FloatArray) -> tuple[float, float, float, float]:
        raise NotImplementedError

    @staticmethod
    def _law_mixed(x: FloatArray, mode: int, sp: FloatArray, k: FloatArray) -> FloatArray:
        raise NotImplementedError

    @property
    def constants(self) -> FloatArray:
        """The law's constant vector (gains, vehicle constants, mixer), as its kernel reads it."""
        return self._k

    def demand(self, x: FloatArray, sp: ControlSetpoint) -> tuple[FloatArray, float]:
        mx, my, mz, thrust = self._law(x, *_sp_vector(sp), self._k)
        return np.array([mx, my, mz]), thrust

    def __call__(self, x: FloatArray, sp: ControlSetpoint) -> FloatArray:
        mode, vector = _sp_vector(sp)
        return self._law_mixed(x, mode, vector, self._k)


@dataclass(frozen=True, slots=True)
class PaperPD(_Mixed):
    """The paper's PD (eq. 8, Fig. 4, corrected eq. 6); the law is ``control.kernels.paper_pd``.

    Attitude setpoints drive eq. 8's angle PD directly; rate setpoints its damping alone,
    M = J kd (w_d - w), so no gain is added (``control.kernels.pd_rate``).
    """

    gains: PaperPDGains
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    gravity_m_s2: float
    mixer: Mixer
    _k: FloatArray = field(init=False, repr=False)
    _law = staticmethod(ck.paper_pd)
    _law_mixed = staticmethod(ck.paper_pd_rotors)

    def __post_init__(self) -> None:
        g = self.gains
        object.__setattr__(self, "_k", np.array([
            g.kp_z, g.kd_z, g.kp_xy, g.kd_xy, g.kp_att, g.kd_att, g.kp_yaw, g.kd_yaw,
            math.sin(math.radians(g.max_tilt_deg)), float(g.tilt_compensation),
            self.mass_kg, *self.inertia_kg_m2, self.gravity_m_s2, *_mixer_slots(self.mixer)]))


@dataclass(frozen=True, slots=True)
class Cascade(_Mixed):
    """The toolbox's cascade; the law is ``control.kernels.cascade``.

    ``gravity_m_s2`` turns feed-forward acceleration into tilt (a / g) and thrust (T0 (1 - a_d / g));
    rate setpoints use the attitude law's inner loop, tau = P D (w_d - w) (``control.kernels.cascade_rate``).
    """

    gains: CascadeGains
    gravity_m_s2: float
    mixer: Mixer
    _k: FloatArray = field(init=False, repr=False)
    _law = staticmethod(ck.cascade)
    _law_mixed = staticmethod(ck.cascade_rotors)

    def __post_init__(self) -> None:
        g = self.gains
        object.__setattr__(self, "_k", np.array([g.thrust_ff_n, g.p_z, g.d_z, g.p_xy, g.d_xy, g.p_att, g.d_att,
                                                 g.p_yaw, g.d_yaw, self.gravity_m_s2, *_mixer_slots(self.mixer)]))


def build_controller(params: ControllerParams, vehicle: VehicleParams) -> PaperPD | Cascade:
    """The controller of ``params`` with its mixer, for ``vehicle``."""
    mixer = build_mixer(params.mixer, vehicle, params.rotor_speed_min_rad_s, params.rotor_speed_max_rad_s)
    if params.kind == "paper_pd":
        assert params.paper_pd is not None
        return PaperPD(params.paper_pd, vehicle.mass_kg, vehicle.inertia_kg_m2, vehicle.gravity_m_s2, mixer)
    assert params.cascade is not None
    return Cascade(params.cascade, vehicle.gravity_m_s2, mixer)
