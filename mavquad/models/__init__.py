"""Model registry: both quadrotor models behind one interface, chosen by name.

``build_model("simple" | "full", vehicle)`` returns a :class:`Model` whose ``derivative(x, w)``
and ``step(x, w, dt)`` take the state of ``mavquad.state`` and signed rotor speeds (rad/s) in
the rotor order of the vehicle's frame (``mavquad.frames``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mavquad.frames import rotor_positions, rotor_spins
from mavquad.models import kernels
from mavquad.params import VehicleParams
from mavquad.state import FloatArray

__all__ = ["HUB_VELOCITY", "MODELS", "Model", "ModelOptions", "build_model", "rotor_drag_n_s_per_m"]

MODELS: dict[str, int] = {"simple": kernels.MODEL_SIMPLE, "full": kernels.MODEL_FULL}
HUB_VELOCITY = ("toolbox", "body")


@dataclass(frozen=True, slots=True, kw_only=True)
class ModelOptions:
    """Model 2's switches (Model 1 ignores them), and one Model 1 option.

    hub_velocity: "toolbox" adds the world-frame velocity to body vectors as the toolbox does
    (model2.md quirk 1); "body" uses R^T v, the physically consistent relative velocity.
    model1_rotor_drag: Model 1 only; adds to its K1, K2 the rotor drag that Model 2's flapping
    produces near hover (:func:`rotor_drag_n_s_per_m`), so that both models feel a comparable
    horizontal force in wind. Off by default: the paper's K1..K6 are 0 (docs/realism.md).
    """

    flapping: bool = True
    gyroscopic: bool = True
    hub_velocity: str = "toolbox"
    model1_rotor_drag: bool = False


@dataclass(frozen=True, slots=True)
class Model:
    """A model bound to a vehicle: the plant vector is compiled once, here."""

    name: str
    vehicle: VehicleParams
    options: ModelOptions
    kind: int = field(repr=False)
    plant: FloatArray = field(repr=False)
    spins: FloatArray = field(repr=False)

    def derivative(self, x: FloatArray, w: FloatArray) -> FloatArray:
        """State derivative for state ``x`` and signed rotor speeds ``w`` (rad/s)."""
        return kernels.deriv(self.kind, np.asarray(x, float), np.asarray(w, float), self.plant)

    def step(self, x: FloatArray, w: FloatArray, dt: float) -> FloatArray:
        """One RK4 step of ``dt`` seconds with ``w`` held."""
        return kernels.rk4_step(self.kind, x, w, self.plant, dt)

    def hover_speeds(self) -> FloatArray:
        """Signed rotor speeds that hold the vehicle level at rest."""
        return self.spins * self.vehicle.hover_rotor_speed_rad_s()


def rotor_drag_n_s_per_m(vehicle: VehicleParams) -> float:
    """Model 2's horizontal rotor drag per m/s of airspeed at hover, N s/m (linearised flapping).

    Each rotor's thrust tilts by a1s = (8/3 theta0 + 2 theta1) mu with mu = V / (w_h r): summed over
    the rotors at hover thrust, F = m g (8/3 theta0 + 2 theta1) V / (w_h r). 0.1125 N s/m for the
    toolbox vehicle (shared/reference/model2.md 2.1).
    """
    r = vehicle.rotor
    slope = 8.0 / 3.0 * r.theta0_rad + 2.0 * r.theta1_rad
    return vehicle.mass_kg * vehicle.gravity_m_s2 * slope / (vehicle.hover_rotor_speed_rad_s() * r.radius_m)


def compile_plant(vehicle: VehicleParams, options: ModelOptions) -> FloatArray:
    """Pack the vehicle and switches into the flat plant vector the kernels read (wind slots 0: still air)."""
    p = np.zeros(kernels.N_PLANT)
    r = vehicle.rotor
    p[kernels.G] = vehicle.gravity_m_s2
    p[kernels.MASS] = vehicle.mass_kg
    p[kernels.JX], p[kernels.JY], p[kernels.JZ] = vehicle.inertia_kg_m2
    p[kernels.B] = r.thrust_factor
    p[kernels.KQ] = r.torque_factor
    p[kernels.RADIUS] = r.radius_m
    p[kernels.GAMMA] = r.lock_number
    p[kernels.TH0] = r.theta0_rad
    p[kernels.TH1] = r.theta1_rad
    p[kernels.KLIN:kernels.KLIN + 3] = vehicle.drag.linear_n_s_per_m
    if options.model1_rotor_drag:
        p[kernels.KLIN:kernels.KLIN + 2] += rotor_drag_n_s_per_m(vehicle)
    p[kernels.KANG:kernels.KANG + 3] = vehicle.drag.angular_n_m_s_per_rad
    p[kernels.POS:kernels.POS + 12] = rotor_positions(vehicle.frame).ravel()
    p[kernels.FLAP] = float(options.flapping)
    p[kernels.GYRO] = float(options.gyroscopic)
    p[kernels.VREL_BODY] = float(options.hub_velocity == "body")
    p[kernels.WIND:kernels.WIND + 3] = 0.0
    p[kernels.BODY_DRAG] = 0.5 * r.air_density_kg_m3 * vehicle.drag.body_cd_area_m2
    return p


def build_model(name: str, vehicle: VehicleParams, options: ModelOptions | None = None) -> Model:
    """Build model ``name`` ("simple" = Model 1, "full" = Model 2) for ``vehicle``."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    options = options or ModelOptions()
    if options.hub_velocity not in HUB_VELOCITY:
        raise ValueError(f"hub_velocity must be one of {HUB_VELOCITY}, got {options.hub_velocity!r}")
    return Model(name, vehicle, options, MODELS[name], compile_plant(vehicle, options),
                 rotor_spins(vehicle.frame))
