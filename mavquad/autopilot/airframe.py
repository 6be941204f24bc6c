"""The airframe and gain tunables: defaults from the loaded files, and what they describe.

``defaults`` reads the tunables whose default is "from the files" (NaN in ``TUNABLES``) off the
vehicle, controller, model name and model options; ``compose`` turns the current values back into
the model name, vehicle, controller and options to build. The two are inverses, so a vehicle built
from its own defaults is the vehicle that was loaded.
"""

from __future__ import annotations

import dataclasses
import math

from mavquad.autopilot.tunables import TUNABLES
from mavquad.models import ModelOptions
from mavquad.params import ControllerParams, VehicleParams

__all__ = ["compose", "defaults"]

GAIN_GROUPS = ("paper_pd", "cascade")


def defaults(vehicle: VehicleParams, controller: ControllerParams, model: str,
             options: ModelOptions) -> dict[str, float]:
    """Every tunable's starting value."""
    airframe = {"model": 1 if model == "simple" else 2, "mass_kg": vehicle.mass_kg,
                "arm_length_m": vehicle.frame.arm_length_m, "rotor_height_m": vehicle.frame.rotor_height_m,
                "ixx": vehicle.inertia_kg_m2[0], "iyy": vehicle.inertia_kg_m2[1], "izz": vehicle.inertia_kg_m2[2],
                "flapping": float(options.flapping), "gyroscopic": float(options.gyroscopic),
                "hub_velocity": float(options.hub_velocity == "body")}
    values = {}
    for t in TUNABLES:
        if not math.isnan(t.default):
            values[t.name] = t.default
        elif t.group == "airframe":
            values[t.name] = float(airframe[t.field])
        else:
            gains = getattr(controller, t.group)
            values[t.name] = float(getattr(gains, t.field)) if gains is not None else math.nan
    return values


def compose(values: dict[str, float], vehicle: VehicleParams, controller: ControllerParams,
            base_options: ModelOptions | None = None) -> tuple[str, VehicleParams, ControllerParams, ModelOptions]:
    """Model name, vehicle, controller and options as ``values`` say (options no tunable names keep
    ``base_options``' values, e.g. Model 1's rotor drag)."""
    v = dataclasses.replace(
        vehicle, mass_kg=values["SIM_MASS_KG"],
        inertia_kg_m2=(values["SIM_IXX"], values["SIM_IYY"], values["SIM_IZZ"]),
        frame=dataclasses.replace(vehicle.frame, arm_length_m=values["SIM_ARM_LEN_M"],
                                  rotor_height_m=values["SIM_ROTOR_H_M"]))
    c = controller
    for group in GAIN_GROUPS:
        gains = getattr(c, group)
        if gains is not None:
            fields = {t.field: values[t.name] for t in TUNABLES if t.group == group}
            c = dataclasses.replace(c, **{group: dataclasses.replace(gains, **fields)})
    options = dataclasses.replace(base_options or ModelOptions(), flapping=bool(values["SIM_FLAPPING"]),
                                  gyroscopic=bool(values["SIM_GYRO"]),
                                  hub_velocity="body" if values["SIM_HUB_VEL"] else "toolbox")
    return ("simple" if values["SIM_MODEL"] == 1 else "full"), v, c, options
