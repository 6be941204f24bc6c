"""The sweepable keys: dotted paths into one flight's whole setup, and how a row of values becomes a flight.

A :class:`Setup` is everything one flight of a sweep needs, as frozen dataclasses: the vehicle file
(``VehicleParams``), the controller file (``ControllerParams``), Model 2's switches, the contact
limits, the run settings (step, duration), the reference's timing and profile, and offsets of the
initial state from rest at the mission's start. A KEY is the dotted path of one leaf
(``vehicle.frame.arm_length_m``, ``controller.cascade.p_att``, ``sim.dt_s``, ``init.north_m``);
tuples have one key per element (``vehicle.inertia_kg_m2.xx``) and ``vehicle.inertia_scale``
multiplies all three inertias. The table is derived from the dataclasses themselves, so a new
parameter field is a new key; meanings come from the fields' comments, units from their names.

:func:`flight_config` applies a row of values and validates the result with the parameter
loaders' own checks (``params.validate_vehicle`` / ``validate_controller``), so a bad value is
refused with its key named, exactly as in a parameter file.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavquad.batch import FlightConfig
from mavquad.control.controllers import build_controller
from mavquad.control.reference import WaypointReference, paper_reference
from mavquad.experiment import PAPER_DURATION_S
from mavquad.models import HUB_VELOCITY, ModelOptions, build_model
from mavquad.models import kernels as mk
from mavquad.params import (
    LAYOUTS,
    MIXERS,
    ControllerParams,
    ParamsError,
    VehicleParams,
    load_controller,
    load_vehicle,
    validate_controller,
    validate_vehicle,
)
from mavquad.simulate import ContactLimits
from mavquad.state import hover_state
from mavquad.sweep.cli import MODEL_NAMES
from mavquad.wind import WindField, WindParams

__all__ = ["INERTIA_SCALE", "KEYS", "Key", "Setup", "apply", "base_setup", "default", "flight_config", "key",
           "parse_value"]

Value = float | int | bool | str

INERTIA_SCALE = "vehicle.inertia_scale"
# the paper's controllers per model (experiment.paper_runs): Model 1 the paper's PD, Model 2 the toolbox's sl_quadrotor
DEFAULT_CONTROLLER = {"simple": "paper_pd", "full": "sl_quadrotor_cascade"}


@dataclass(frozen=True, slots=True, kw_only=True)
class SimSettings:
    """How the flight is integrated."""

    dt_s: float = 1e-3  # RK4 physics step
    duration_s: float = PAPER_DURATION_S  # flight length (the paper's t_f)


@dataclass(frozen=True, slots=True, kw_only=True)
class ReferenceSettings:
    """The paper's mission reference (``control.reference.paper_reference``)."""

    profile: str = "minjerk"  # between waypoints: minjerk (smooth) or step (the next waypoint at once)
    leg_s: float = 7.0  # duration of each of the two legs
    hold_s: float = 1.0  # hold at the start point before leg 1
    pause_s: float = 2.0  # pause at the via point


@dataclass(frozen=True, slots=True, kw_only=True)
class InitOffsets:
    """The initial state: at rest at the mission's start point plus these offsets."""

    north_m: float = 0.0  # initial position offset, north
    east_m: float = 0.0  # initial position offset, east
    down_m: float = 0.0  # initial position offset, down (positive is lower)
    roll_deg: float = 0.0  # initial roll
    pitch_deg: float = 0.0  # initial pitch
    yaw_deg: float = 0.0  # initial heading offset from the start heading


@dataclass(frozen=True, slots=True, kw_only=True)
class SteadyWind:
    """A steady wind through the flight (``mavquad.wind``'s conventions; the compiled flights hold it
    constant, so there is no turbulence in a sweep: docs/sweeps.md)."""

    speed_m_s: float = 0.0  # steady wind speed (SIM_WIND_SPD)
    from_deg: float = 180.0  # the direction it comes from, clockwise from north (SIM_WIND_DIR)
    elevation_deg: float = 0.0  # its vertical angle, +90 an updraft (SIM_WIND_DIR_Z)

    def air_velocity_ned(self) -> tuple[float, float, float]:
        """The air's velocity (NED, m/s); raises ValueError naming the field for a bad value."""
        params = WindParams(wind_spd=self.speed_m_s, wind_dir=self.from_deg, wind_dir_z=self.elevation_deg)
        return WindField(params).sample(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class Setup:
    """Everything one flight of a sweep needs; a KEY is a dotted path into it."""

    model_name: str  # "simple" (Model 1) or "full" (Model 2): the --model option, not a key
    vehicle: VehicleParams
    controller: ControllerParams
    model: ModelOptions = field(default_factory=ModelOptions)
    limits: ContactLimits = field(default_factory=ContactLimits)
    sim: SimSettings = field(default_factory=SimSettings)
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)
    init: InitOffsets = field(default_factory=InitOffsets)
    wind: SteadyWind = field(default_factory=SteadyWind)


# tuple fields: a key per element, named
_ELEMENTS = {"inertia_kg_m2": ("xx", "yy", "zz"), "linear_n_s_per_m": ("x", "y", "z"),
             "angular_n_m_s_per_rad": ("roll", "pitch", "yaw")}
_CHOICES: dict[str, tuple[str, ...]] = {"vehicle.frame.layout": LAYOUTS, "controller.mixer": MIXERS,
                                        "reference.profile": ("minjerk", "step"), "model.hub_velocity": HUB_VELOCITY}
_NOT_KEYS = {"model_name", "vehicle.name", "controller.name", "controller.kind"}  # identity, not parameters
_UNITS = (("_n_m_s_per_rad", "N m s/rad"), ("_n_s_per_m", "N s/m"), ("_per_rad", "1/rad"), ("_kg_m2", "kg m^2"),
          ("_kg_m3", "kg/m^3"), ("_m_s2", "m/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_kg", "kg"),
          ("_deg", "deg"), ("_hz", "Hz"), ("_n", "N"), ("_m", "m"), ("_s", "s"))


@dataclass(frozen=True, slots=True)
class Key:
    """One sweepable parameter: its dotted path, type, unit and meaning."""

    name: str
    kind: type  # float, int, bool or str
    unit: str
    meaning: str
    choices: tuple[str, ...] | None = None

    @property
    def numeric(self) -> bool:
        return self.kind in (float, int)


def _comments(cls: type) -> dict[str, str]:
    """Field name -> its trailing ``# comment`` in the class source (the meaning the parameter files document)."""
    out = {}
    for line in inspect.getsource(cls).splitlines():
        m = re.match(r"\s+(\w+): [^#]+#\s*(.+)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def _unit(name: str) -> str:
    return next((unit for suffix, unit in _UNITS if name.endswith(suffix)), "")


def _humanize(name: str, unit: str) -> str:
    """A field name without its unit suffix, in words."""
    suffix = next((sfx for sfx, u in _UNITS if u == unit and name.endswith(sfx)), "")
    return name[:len(name) - len(suffix)].replace("_", " ")


def _walk(cls: type, prefix: str) -> list[Key]:
    """Every leaf of dataclass ``cls`` under ``prefix`` as a key."""
    keys: list[Key] = []
    hints = typing.get_type_hints(cls)
    comments = _comments(cls)
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        if path in _NOT_KEYS:
            continue
        hint = hints[f.name]
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        unit = "" if hint in (bool, str) else _unit(f.name)
        meaning = comments.get(f.name, _humanize(f.name, unit))
        m = re.match(r"(1/s\^2|1/s|N/m|N m/rad|rad/m|s)(?:$|[:,] (.*))", meaning)  # a gain's comment: unit first
        if m:
            unit, meaning = m.group(1), f"gain {f.name}" + (f": {m.group(2)}" if m.group(2) else "")
        if dataclasses.is_dataclass(hint):
            keys += _walk(typing.cast(type, hint), f"{path}.")
        elif typing.get_origin(hint) is tuple:
            keys += [Key(f"{path}.{e}", float, unit, f"{meaning} ({e})") for e in _ELEMENTS[f.name]]
        else:
            keys.append(Key(path, hint, unit, meaning, _CHOICES.get(path)))
    return keys


KEYS: dict[str, Key] = {k.name: k for k in [
    *_walk(Setup, ""),
    Key(INERTIA_SCALE, float, "", "factor on all three inertias (applied after any per-axis key)"),
]}


def key(name: str) -> Key:
    """The key called ``name``, or a ParamsError naming it."""
    try:
        return KEYS[name]
    except KeyError:
        raise ParamsError(f"unknown sweep key {name!r} (mavquad sweep --list-keys lists them)") from None


def parse_value(k: Key, text: str) -> Value:
    """One value of key ``k`` from its text (a number, true/false, or one of the key's choices)."""
    text = text.strip()
    if k.kind is float:
        try:
            v = float(text)
        except ValueError:
            raise ParamsError(f"{k.name}: expected a number, got {text!r}") from None
        if not math.isfinite(v):
            raise ParamsError(f"{k.name}: must be finite, got {text!r}")
        return v
    if k.kind is int:
        try:
            return int(text)
        except ValueError:
            raise ParamsError(f"{k.name}: expected an integer, got {text!r}") from None
    if k.kind is bool:
        if text.lower() not in ("true", "false"):
            raise ParamsError(f"{k.name}: expected true or false, got {text!r}")
        return text.lower() == "true"
    if k.choices is not None and text not in k.choices:
        raise ParamsError(f"{k.name}: must be one of {k.choices}, got {text!r}")
    return text


def base_setup(model: str, vehicle: str, controller: str | None = None, duration_s: float | None = None) -> Setup:
    """The base of a sweep, as ``mavquad paper`` flies it: Model 2 on the toolbox's "plus" frame.

    ``controller`` None is the paper's choice for the model (``experiment.paper_runs``).
    """
    if model not in MODEL_NAMES:
        raise ParamsError(f"--model: must be one of {MODEL_NAMES}, got {model!r}")
    v = load_vehicle(vehicle)
    if model == "full":
        v = dataclasses.replace(v, frame=dataclasses.replace(v.frame, layout="plus"))
    sim = SimSettings() if duration_s is None else SimSettings(duration_s=duration_s)
    setup = Setup(model_name=model, vehicle=v, controller=load_controller(controller or DEFAULT_CONTROLLER[model]),
                  sim=sim)
    _check_run(setup)
    return setup


def default(setup: Setup, name: str) -> Value | None:
    """The value of key ``name`` in ``setup`` (None: the controller has no such gain table)."""
    if name == INERTIA_SCALE:
        return 1.0
    obj: Any = setup
    for part in name.split("."):
        if obj is None:
            return None
        obj = obj[_ELEMENT_INDEX[part]] if isinstance(obj, tuple) else getattr(obj, part)
    return typing.cast(Value | None, obj)


_ELEMENT_INDEX = {e: i for names in _ELEMENTS.values() for i, e in enumerate(names)}


def _replace(obj: Any, parts: list[str], value: Value, name: str) -> Any:
    """``obj`` with the leaf at ``parts`` set to ``value``."""
    if isinstance(obj, tuple):
        i = _ELEMENT_INDEX[parts[0]]
        return (*obj[:i], value, *obj[i + 1:])
    if obj is None:
        raise ParamsError(f"{name}: this controller has no {parts[0] if parts else name} gains (its kind differs)")
    child = getattr(obj, parts[0])
    new = value if len(parts) == 1 else _replace(child, parts[1:], value, name)
    return dataclasses.replace(obj, **{parts[0]: new})


def apply(setup: Setup, values: Mapping[str, Value]) -> Setup:
    """``setup`` with each key set to its value, validated as the parameter loaders validate files."""
    for name, value in values.items():
        if name != INERTIA_SCALE:
            setup = _replace(setup, name.split("."), value, name)
    if INERTIA_SCALE in values:
        scale = float(values[INERTIA_SCALE])
        v = setup.vehicle
        setup = dataclasses.replace(setup, vehicle=dataclasses.replace(
            v, inertia_kg_m2=typing.cast(tuple[float, float, float], tuple(scale * j for j in v.inertia_kg_m2))))
    validate_vehicle(setup.vehicle, "vehicle")
    validate_controller(setup.controller, "controller")
    _check_run(setup)
    return setup


def _check_run(s: Setup) -> None:
    """The run settings' own ranges (the vehicle and controller have the loaders' checks)."""
    checks = (("sim.dt_s", s.sim.dt_s > 0), ("sim.duration_s", s.sim.duration_s >= 0),
              ("reference.leg_s", s.reference.leg_s > 0), ("reference.hold_s", s.reference.hold_s >= 0),
              ("reference.pause_s", s.reference.pause_s > 0),
              ("limits.max_impact_speed_m_s", s.limits.max_impact_speed_m_s > 0),
              ("limits.max_touchdown_tilt_deg", 0 < s.limits.max_touchdown_tilt_deg <= 180),
              ("limits.max_tilt_deg", 0 < s.limits.max_tilt_deg <= 180))
    for name, ok in checks:
        if not ok:
            raise ParamsError(f"{name}: out of range, got {default(s, name)!r}")


def flight_config(setup: Setup, base: Setup | None = None) -> FlightConfig:
    """The flight of ``setup``: its model, controller, mission reference and initial state.

    With ``base``, the controller and its mixer are built for ``base``'s vehicle (a robustness
    study: the controller does not know the perturbed plant); otherwise for ``setup``'s own.
    """
    r = setup.reference
    reference: WaypointReference = paper_reference(r.profile, r.leg_s, r.hold_s, r.pause_s)
    start = reference(0.0)
    o = setup.init
    x0 = hover_state((start.pos_ned[0] + o.north_m, start.pos_ned[1] + o.east_m, start.pos_ned[2] + o.down_m),
                     start.yaw_rad + math.radians(o.yaw_deg))
    x0[3], x0[4] = math.radians(o.roll_deg), math.radians(o.pitch_deg)
    designed_for = (base or setup).vehicle
    model = build_model(setup.model_name, setup.vehicle, setup.model)
    try:
        air = setup.wind.air_velocity_ned()
    except ValueError as exc:
        raise ParamsError(f"wind ({exc})") from None
    if setup.wind.speed_m_s != 0.0:  # calm air leaves the plant's wind slots at exactly 0
        model.plant[mk.WIND:mk.WIND + 3] = air
    return FlightConfig(model=model,
                        controller=build_controller(setup.controller, designed_for), reference=reference,
                        x0=np.asarray(x0), duration_s=setup.sim.duration_s, dt_s=setup.sim.dt_s,
                        controller_rate_hz=setup.controller.rate_hz, limits=setup.limits)
