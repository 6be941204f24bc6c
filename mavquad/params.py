"""Frozen parameter dataclasses and the TOML loader that validates them.

Every physical quantity is SI; the unit is in the field name (``_m``, ``_kg``, ``_deg`` ...)
or, for coefficients without a natural unit, in the field's docstring comment. Loading is
strict: unknown keys, missing keys, wrong types, non-finite numbers and non-positive masses
or inertias are rejected with a :class:`ParamsError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "CascadeGains",
    "ControllerParams",
    "DragParams",
    "FrameParams",
    "PaperPDGains",
    "ParamsError",
    "RotorParams",
    "VehicleParams",
    "load_controller",
    "load_vehicle",
    "params_dir",
]

LAYOUTS = ("x", "plus")
CONTROLLERS = ("paper_pd", "cascade")
MIXERS = ("exact", "paper_eq3", "matlab_cm4")


class ParamsError(ValueError):
    """A parameter file or value is invalid; the message names the file and the key."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameParams:
    """Rotor geometry: where the hubs are relative to the centre of gravity (body FRD)."""

    layout: str  # "x" (paper Fig. 1, rotors 1..4 = FR, FL, RL, RR) or "plus" (toolbox N, E, S, W)
    arm_length_m: float  # CoG to rotor hub, in the rotor plane (paper l, toolbox d)
    rotor_height_m: float  # z of the hubs in body FRD: negative = rotor plane above the CoG (toolbox h)


@dataclass(frozen=True, slots=True, kw_only=True)
class RotorParams:
    """One rotor's aerodynamics and blade geometry (Pounds/Corke lumped model)."""

    radius_m: float
    thrust_coeff: float  # C_T, non-dimensional: T = C_T rho A (omega r)^2
    torque_coeff: float  # C_Q, non-dimensional: Q = C_Q rho A r (omega r)^2
    air_density_kg_m3: float
    lift_slope_per_rad: float  # blade lift-curve slope a
    chord_m: float
    blade_count: int
    blade_mass_kg: float
    hub_clamp_mass_kg: float
    root_clamp_offset_m: float
    root_angle_deg: float  # theta_0
    tip_angle_deg: float  # theta_t

    @property
    def disc_area_m2(self) -> float:
        return math.pi * self.radius_m**2

    @property
    def thrust_factor(self) -> float:
        """b in T = b omega^2, N s^2 (= C_T rho A r^2, eq. 9-10 corrected)."""
        return self.thrust_coeff * self.air_density_kg_m3 * self.disc_area_m2 * self.radius_m**2

    @property
    def torque_factor(self) -> float:
        """k in Q = k omega^2, N m s^2 (= C_Q rho A r^3, eq. 11)."""
        return self.torque_coeff * self.air_density_kg_m3 * self.disc_area_m2 * self.radius_m**3

    @property
    def lock_number(self) -> float:
        """gamma = rho a c r^4 / (I_b + I_c), non-dimensional, as mdl_quadrotor computes it."""
        r, ec = self.radius_m, self.root_clamp_offset_m
        blade_inertia = self.blade_mass_kg * (r - ec) ** 2 / 4
        clamp_inertia = self.hub_clamp_mass_kg * ec**2 / 4
        return (
            self.air_density_kg_m3 * self.lift_slope_per_rad * self.chord_m * r**4
            / (blade_inertia + clamp_inertia)
        )

    @property
    def theta0_rad(self) -> float:
        return self.root_angle_deg * (math.pi / 180)

    @property
    def theta1_rad(self) -> float:
        """Blade twist theta_t - theta_0."""
        return self.tip_angle_deg * (math.pi / 180) - self.theta0_rad


@dataclass(frozen=True, slots=True, kw_only=True)
class DragParams:
    """Model 1's linear drag coefficients K1..K6 of the paper's eq. 2 (default 0), Model 2's frame drag.

    Both act on the air-relative velocity v - wind (docs/realism.md).
    """

    linear_n_s_per_m: tuple[float, float, float]  # K1, K2, K3 on x, y, z velocity (world)
    angular_n_m_s_per_rad: tuple[float, float, float]  # K5 roll, K4 pitch, K6 yaw (Euler rates)
    body_cd_area_m2: float = 0.0  # Model 2 frame drag Cd A, m^2: F = -0.5 rho Cd A |v_air| v_air (toolbox: 0)


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleParams:
    """A whole airframe: mass, inertia, gravity, rotor geometry and aerodynamics."""

    name: str
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]  # principal: J_xx (roll), J_yy (pitch), J_zz (yaw)
    gravity_m_s2: float
    frame: FrameParams
    rotor: RotorParams
    drag: DragParams

    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the weight."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4 * self.rotor.thrust_factor))


@dataclass(frozen=True, slots=True, kw_only=True)
class PaperPDGains:
    """Gains of the paper's eq. 8 PD and the x, y position loop of its Fig. 4 (z-up frame)."""

    kp_z: float  # 1/s^2
    kd_z: float  # 1/s
    kp_xy: float  # 1/s^2: desired horizontal acceleration per metre of error
    kd_xy: float  # 1/s
    kp_att: float  # 1/s^2, roll and pitch (theta, phi)
    kd_att: float  # 1/s
    kp_yaw: float  # 1/s^2
    kd_yaw: float  # 1/s
    max_tilt_deg: float  # limit on the roll/pitch demand of the inverted eq. 6
    tilt_compensation: bool  # divide u1 by cos(theta)cos(phi) (erratum 10); paper: false


@dataclass(frozen=True, slots=True, kw_only=True)
class CascadeGains:
    """The toolbox's cascade (sl_quadrotor / RVC3): u = P (error - D rate), D a time constant."""

    thrust_ff_n: float  # T0, thrust feed-forward
    p_z: float  # N/m
    d_z: float  # s
    p_xy: float  # rad/m
    d_xy: float  # s
    p_att: float  # N m/rad
    d_att: float  # s
    p_yaw: float  # N m/rad
    d_yaw: float  # s


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerParams:
    """A controller, its mixer and its sampling, as one file in params/controllers/."""

    name: str
    kind: str  # "paper_pd" or "cascade"
    mixer: str  # "exact", "paper_eq3" or "matlab_cm4" (see docs/control.md)
    rate_hz: float  # controller sample rate; 0 means every physics step
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    paper_pd: PaperPDGains | None = None
    cascade: CascadeGains | None = None


T = TypeVar("T")


def params_dir() -> Path:
    """The params/ folder shipped with mavquad (installed beside the package)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "_params", here.parent / "params"):
        if candidate.is_dir():
            return candidate
    raise ParamsError(f"params folder not found beside {here}")


def _resolve(path: str | Path, sub: str) -> Path:
    """A path as given, or a bare name looked up in the shipped params/<sub>/ folder."""
    p = Path(path)
    if p.exists():
        return p
    shipped = params_dir() / sub / (p.name if p.suffix else f"{p.name}.toml")
    if shipped.exists():
        return shipped
    raise ParamsError(f"{path}: no such file (nor params/{sub}/{shipped.name})")


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ParamsError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"{path}: not valid TOML ({exc})") from None


def _check_value(value: Any, hint: Any, where: str) -> Any:
    """Check one value against a field's type hint; return it converted (int -> float)."""
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamsError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ParamsError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamsError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParamsError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list) or len(value) != len(args):
            raise ParamsError(f"{where}: expected a list of {len(args)} numbers, got {value!r}")
        return tuple(_check_value(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return _check_value(value, inner[0], where)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ParamsError(f"{where}: expected a table, got {value!r}")
        return _build(typing.cast(type, hint), value, where)
    raise ParamsError(f"{where}: unsupported field type {hint!r}")  # pragma: no cover


def _build(cls: type[T], table: dict[str, Any], where: str) -> T:
    """Build dataclass ``cls`` from a TOML table, strictly."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ParamsError(f"{where}: unknown key {unknown[0]!r}")
    values: dict[str, Any] = {}
    for name, field in fields.items():
        key = f"{where}.{name}"
        if name not in table:
            if field.default is dataclasses.MISSING:
                raise ParamsError(f"{key}: missing")
            continue
        values[name] = _check_value(table[name], hints[name], key)
    return cls(**values)


def _positive(value: float, where: str) -> None:
    if not value > 0:
        raise ParamsError(f"{where}: must be positive, got {value!r}")


def validate_vehicle(v: VehicleParams, where: str = "vehicle") -> VehicleParams:
    """Physical sanity: positive mass, inertia, rotor constants; a known layout."""
    _positive(v.mass_kg, f"{where}.mass_kg")
    for i, j in enumerate(v.inertia_kg_m2):
        _positive(j, f"{where}.inertia_kg_m2[{i}]")
    _positive(v.gravity_m_s2, f"{where}.gravity_m_s2")
    _positive(v.frame.arm_length_m, f"{where}.frame.arm_length_m")
    if v.frame.layout not in LAYOUTS:
        raise ParamsError(f"{where}.frame.layout: must be one of {LAYOUTS}, got {v.frame.layout!r}")
    r = v.rotor
    for name in ("radius_m", "thrust_coeff", "torque_coeff", "air_density_kg_m3", "lift_slope_per_rad",
                 "chord_m", "blade_mass_kg"):
        _positive(getattr(r, name), f"{where}.rotor.{name}")
    if r.blade_count < 1:
        raise ParamsError(f"{where}.rotor.blade_count: must be at least 1, got {r.blade_count}")
    for i, k in enumerate(v.drag.linear_n_s_per_m + v.drag.angular_n_m_s_per_rad):
        if k < 0:
            raise ParamsError(f"{where}.drag: coefficient {i} must be >= 0, got {k}")
    if v.drag.body_cd_area_m2 < 0:
        raise ParamsError(f"{where}.drag.body_cd_area_m2: must be >= 0, got {v.drag.body_cd_area_m2}")
    return v


def validate_controller(c: ControllerParams, where: str = "controller") -> ControllerParams:
    """A known kind and mixer, its gain table present, sane rotor-speed limits."""
    if c.kind not in CONTROLLERS:
        raise ParamsError(f"{where}.kind: must be one of {CONTROLLERS}, got {c.kind!r}")
    if c.mixer not in MIXERS:
        raise ParamsError(f"{where}.mixer: must be one of {MIXERS}, got {c.mixer!r}")
    if getattr(c, c.kind) is None:
        raise ParamsError(f"{where}.{c.kind}: missing (the gains of kind {c.kind!r})")
    if c.rate_hz < 0:
        raise ParamsError(f"{where}.rate_hz: must be >= 0, got {c.rate_hz}")
    if not 0 <= c.rotor_speed_min_rad_s < c.rotor_speed_max_rad_s:
        raise ParamsError(f"{where}.rotor_speed_min_rad_s: must be >= 0 and below the maximum")
    return c


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load a vehicle file (a path, or a name in params/vehicles/)."""
    p = _resolve(path, "vehicles")
    data = _read_toml(p)
    if set(data) != {"vehicle"}:
        extra = sorted(set(data) - {"vehicle"})
        raise ParamsError(f"{p}: unknown table {extra[0]!r}" if extra else f"{p}: missing table [vehicle]")
    return validate_vehicle(_build(VehicleParams, data["vehicle"], f"{p}: vehicle"), f"{p}: vehicle")


def load_controller(path: str | Path) -> ControllerParams:
    """Load a controller file (a path, or a name in params/controllers/)."""
    p = _resolve(path, "controllers")
    data = _read_toml(p)
    if set(data) != {"controller"}:
        extra = sorted(set(data) - {"controller"})
        raise ParamsError(f"{p}: unknown table {extra[0]!r}" if extra else f"{p}: missing table [controller]")
    c = _build(ControllerParams, data["controller"], f"{p}: controller")
    return validate_controller(c, f"{p}: controller")
