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
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mavquad.control import kernels as ck
from mavquad.control.mixer import Mixer, build_mixer
from mavquad.control.reference import Setpoint
from mavquad.params import CascadeGains, ControllerParams, PaperPDGains, VehicleParams
from mavquad.state import FloatArray

__all__ = ["Cascade", "Controller", "PaperPD", "build_controller"]


class Controller(Protocol):
    """Anything that maps (state, setpoint) to signed rotor speeds; may hold no hidden state."""

    @property
    def mixer(self) -> Mixer: ...

    def demand(self, x: FloatArray, sp: Setpoint) -> tuple[FloatArray, float]:
        """Body moments (N m, FRD) and upward thrust (N) wanted now."""
        ...

    def __call__(self, x: FloatArray, sp: Setpoint) -> FloatArray:
        """Signed rotor speeds (rad/s)."""
        ...


def _sp_vector(sp: Setpoint) -> FloatArray:
    return np.array([*sp.pos_ned, *sp.vel_ned, sp.yaw_rad, sp.yaw_rate_rad_s])


class _Mixed:
    """Shared tail of every controller: demand -> mixer."""

    mixer: Mixer

    def _demand(self, x: FloatArray, sp: FloatArray) -> tuple[float, float, float, float]:
        raise NotImplementedError

    def demand(self, x: FloatArray, sp: Setpoint) -> tuple[FloatArray, float]:
        mx, my, mz, thrust = self._demand(x, _sp_vector(sp))
        return np.array([mx, my, mz]), thrust

    def __call__(self, x: FloatArray, sp: Setpoint) -> FloatArray:
        mx, my, mz, thrust = self._demand(x, _sp_vector(sp))
        m = self.mixer
        return ck.mix(m.inverse, m.spins, m.w2_min, m.w2_max, mx, my, mz, thrust)


@dataclass(frozen=True, slots=True)
class PaperPD(_Mixed):
    """The paper's PD (eq. 8, Fig. 4, corrected eq. 6); the law is ``control.kernels.paper_pd``."""

    gains: PaperPDGains
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    gravity_m_s2: float
    mixer: Mixer
    _k: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        g = self.gains
        object.__setattr__(self, "_k", np.array([
            g.kp_z, g.kd_z, g.kp_xy, g.kd_xy, g.kp_att, g.kd_att, g.kp_yaw, g.kd_yaw,
            math.sin(math.radians(g.max_tilt_deg)), float(g.tilt_compensation)]))

    def _demand(self, x: FloatArray, sp: FloatArray) -> tuple[float, float, float, float]:
        jx, jy, jz = self.inertia_kg_m2
        return ck.paper_pd(x, sp, self._k, self.mass_kg, jx, jy, jz, self.gravity_m_s2)


@dataclass(frozen=True, slots=True)
class Cascade(_Mixed):
    """The toolbox's cascade; the law is ``control.kernels.cascade``."""

    gains: CascadeGains
    mixer: Mixer
    _k: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        g = self.gains
        object.__setattr__(self, "_k", np.array([g.thrust_ff_n, g.p_z, g.d_z, g.p_xy, g.d_xy, g.p_att,
                                                 g.d_att, g.p_yaw, g.d_yaw]))

    def _demand(self, x: FloatArray, sp: FloatArray) -> tuple[float, float, float, float]:
        return ck.cascade(x, sp, self._k)


def build_controller(params: ControllerParams, vehicle: VehicleParams) -> PaperPD | Cascade:
    """The controller of ``params`` with its mixer, for ``vehicle``."""
    mixer = build_mixer(params.mixer, vehicle, params.rotor_speed_min_rad_s, params.rotor_speed_max_rad_s)
    if params.kind == "paper_pd":
        assert params.paper_pd is not None
        return PaperPD(params.paper_pd, vehicle.mass_kg, vehicle.inertia_kg_m2, vehicle.gravity_m_s2, mixer)
    assert params.cascade is not None
    return Cascade(params.cascade, mixer)
