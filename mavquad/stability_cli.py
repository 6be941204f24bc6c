"""``mavquad stability``: the closed loop's eigenvalues at hover (continuous, ZOH, RK4) and the verdict.

A thin layer over ``mavquad.stability``; bad flags, keys and values end in one line and exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from typing import TYPE_CHECKING, Any

from mavquad.params import LAYOUTS, ParamsError, load_controller, load_vehicle, validate_controller, validate_vehicle

if TYPE_CHECKING:
    from mavquad.stability import EigenSet, StabilityReport

__all__ = ["add_parser", "apply_setting", "format_report"]


def _number(low_ok: bool) -> Any:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and not low_ok):
            raise argparse.ArgumentTypeError(f"must be finite and {'>= 0' if low_ok else '> 0'}, got {text!r}")
        return v
    return parse


def _setting(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key or not value:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), value.strip()


def _convert(old: Any, text: str, key: str) -> Any:
    """``text`` as the type of the value it replaces."""
    try:
        if isinstance(old, bool):
            if text.lower() not in ("true", "false"):
                raise ValueError
            return text.lower() == "true"
        if isinstance(old, int | float):
            v = type(old)(text)
            if not math.isfinite(v):
                raise ValueError
            return v
        if isinstance(old, tuple):
            parts = tuple(float(p) for p in text.split(","))
            if len(parts) != len(old) or not all(math.isfinite(p) for p in parts):
                raise ValueError
            return parts
    except ValueError:
        raise ParamsError(f"--set {key}: {text!r} is not a valid {type(old).__name__}") from None
    return text


def apply_setting(obj: Any, path: list[str], text: str, key: str) -> Any:
    """``obj`` (a parameter dataclass) with the field at dotted ``path`` replaced by ``text``."""
    if not dataclasses.is_dataclass(obj) or not path or path[0] not in {f.name for f in dataclasses.fields(obj)}:
        raise ParamsError(f"--set {key}: no such key")
    old = getattr(obj, path[0])
    new = apply_setting(old, path[1:], text, key) if len(path) > 1 else _convert(old, text, key)
    if len(path) == 1 and dataclasses.is_dataclass(old):
        raise ParamsError(f"--set {key}: is a table, name one of its keys")
    return dataclasses.replace(obj, **{path[0]: new})  # type: ignore[type-var]


def _cmd_stability(args: argparse.Namespace) -> int:
    from mavquad.control.controllers import build_controller  # the numerics load only when the command runs
    from mavquad.models import build_model
    from mavquad.stability import analyse
    from mavquad.stability_map import HOVER_SETPOINT

    vehicle = load_vehicle(args.vehicle)
    cparams = load_controller(args.controller)
    if args.layout is not None:
        vehicle = dataclasses.replace(vehicle, frame=dataclasses.replace(vehicle.frame, layout=args.layout))
    for key, text in args.set:
        root, *path = key.split(".")
        if root == "vehicle":
            vehicle = apply_setting(vehicle, path, text, key)
        elif root == "controller":
            cparams = apply_setting(cparams, path, text, key)
        else:
            raise ParamsError(f"--set {key}: keys start with 'vehicle.' or 'controller.'")
    validate_vehicle(vehicle, "--set vehicle")
    validate_controller(cparams, "--set controller")
    rate = cparams.rate_hz if args.rate is None else args.rate
    model = build_model(args.model, vehicle)
    try:
        report = analyse(model, build_controller(cparams, vehicle), HOVER_SETPOINT, dt_s=args.dt,
                         controller_rate_hz=rate)
    except ValueError as exc:
        print(f"mavquad stability: {exc}", file=sys.stderr)
        return 2
    head = (f"Model {'1' if args.model == 'simple' else '2'} ({args.model}), vehicle {vehicle.name} "
            f"({vehicle.frame.layout}, arm {vehicle.frame.arm_length_m:g} m), controller {cparams.name} "
            f"(mixer {cparams.mixer})")
    print(head)
    print(format_report(report), end="")
    return 0


def _z(z: complex) -> str:
    return f"{z.real:+.6f}{z.imag:+.6f}j"


def _set_line(s: EigenSet) -> str:
    verdict = "stable  " if s.stable else "UNSTABLE"
    if s.discrete:
        margin = f"max |z| = {abs(s.critical):.6g}, margin 1 - |z| = {s.margin:+.3g}"
        mode = f"lambda = {_z(s.lam)} 1/s, lambda T = {(s.lam * s.period_s).real:+.3g}"
    else:
        margin = f"max Re = {s.critical.real:+.4g} 1/s, margin {s.margin:+.4g} 1/s"
        mode = f"lambda = {_z(s.critical)} 1/s"
    return f"  {s.name:<19s} {verdict} {margin}; critical mode {'/'.join(s.mode)} ({mode})\n"


def format_report(r: StabilityReport) -> str:
    """The trim, the eigenvalue table (each column sorted, least stable first) and the verdicts."""
    import numpy as np

    t = r.linearization.trim
    period = r.every * r.dt_s
    rate = "every step" if r.every == 1 else f"every {r.every} steps"
    out = [f"RK4 step {r.dt_s * 1e3:g} ms, controller {rate} (T = {period * 1e3:g} ms, {1 / period:g} Hz, "
           f"zero-order hold)\n",
           f"trim: n e d = {t.x[0]:+.4f} {t.x[1]:+.4f} {t.x[2]:+.4f} m, max |f(x*, w*)| = {t.residual:.1e}; "
           f"rotors {', '.join(f'{w:+.2f}' for w in t.w)} rad/s\n",
           f"      mixer clip |w| in [{t.w_limits_rad_s[0]:.1f}, {t.w_limits_rad_s[1]:.1f}] rad/s: "
           + ("SATURATED at the trim: the linearisation does not hold\n" if t.saturated else
              f"inside, margin {t.margin_rad_s:.1f} rad/s (valid while no rotor reaches a limit)\n"),
           f"Jacobians: central differences + Richardson; estimated max error of A_cl "
           f"{r.linearization.error.max():.1e} (max |A_cl| {np.abs(r.linearization.a_cl).max():.3g})\n\n"]
    sets = r.sets
    cont = sorted(r.continuous.values, key=lambda v: -v.real)
    cols = [[f"{_z(v):>26s}" for v in cont]]
    header = f"{'continuous lambda (1/s)':>26s}"
    for s in sets[1:]:
        cols.append([f"{_z(v):>22s} {abs(v):9.6f}" for v in sorted(s.values, key=lambda v: -abs(v))])
        header += f"  {s.name + ' z':>22s} {'|z|':>9s}"
    out.append(f" #  {header}\n")
    for i in range(len(cont)):
        out.append(f"{i + 1:2d}  " + "  ".join(c[i] for c in cols) + "\n")
    out.append("\n")
    out += [_set_line(s) for s in sets]
    fast = complex(min(r.continuous.values, key=lambda v: v.real))
    out.append(f"fastest continuous mode lambda = {_z(fast)} 1/s, lambda T = {fast.real * period:+.3g} "
               f"(a held first-order mode is lost beyond lambda T = -2)\n")
    out.append(f"verdict (as simulate flies it: RK4, law held over its period): "
               f"{'STABLE' if r.stable else 'UNSTABLE'}, margin {r.rk4.margin:+.3g}"
               f" (mode {'/'.join(r.rk4.mode)}, lambda T = {(r.rk4.lam * period).real:+.3g})\n")
    return "".join(out)


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("stability", help="closed-loop eigenvalues at hover (continuous, ZOH, RK4) and the verdict")
    p.add_argument("--model", choices=("simple", "full"), default="full", help="simple = Model 1, full = Model 2")
    p.add_argument("--vehicle", default="paper_l1", help="vehicle file or name (params/vehicles)")
    p.add_argument("--layout", choices=LAYOUTS, help="override the frame layout (the paper's Model 2 is 'plus')")
    p.add_argument("--controller", default="sl_quadrotor_cascade", help="controller file or name (params/controllers)")
    p.add_argument("--rate", type=_number(True), metavar="HZ",
                   help="controller rate, Hz; 0 = every physics step (default: the controller file's)")
    p.add_argument("--dt", type=_number(False), default=1e-3, metavar="S", help="RK4 step, s (default 0.001)")
    p.add_argument("--set", type=_setting, action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter, e.g. vehicle.frame.arm_length_m=1.0, controller.mixer=exact, "
                        "controller.cascade.p_att=50 (repeatable)")
    p.set_defaults(func=_cmd_stability)
