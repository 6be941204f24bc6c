"""The paper's section-3 experiment as data: which runs, with which model, vehicle and controller.

A :class:`RunSpec` names everything a run needs; :func:`run` flies it. ``paper_runs`` gives the
four runs of the paper's Figs. 5-8 (Model 1 and Model 2, arm l1 and l2); ``study_runs`` adds
the runs that isolate the causes of its findings (docs/paper-reproduction.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from mavquad.control.controllers import Cascade, PaperPD, build_controller
from mavquad.control.reference import WaypointReference, paper_reference
from mavquad.models import Model, ModelOptions, build_model
from mavquad.params import load_controller, load_vehicle
from mavquad.simulate import SimResult, simulate
from mavquad.state import FloatArray, hover_state
from mavquad.wind import WindField, WindParams

__all__ = ["PAPER_DURATION_S", "RunParts", "RunSpec", "paper_runs", "parts", "run", "study_runs"]

PAPER_DURATION_S = 20.0  # Table 1's t_f


@dataclass(frozen=True, slots=True, kw_only=True)
class RunSpec:
    """One flight of the experiment."""

    name: str
    model: str  # "simple" (Model 1) or "full" (Model 2)
    vehicle: str  # params/vehicles name or path
    controller: str  # params/controllers name or path
    mixer: str | None = None  # override the controller file's mixer
    layout: str | None = None  # override the frame layout (Model 2 is the toolbox's "plus")
    options: ModelOptions = dataclasses.field(default_factory=ModelOptions)
    profile: str = "minjerk"
    dt_s: float = 1e-3
    controller_rate_hz: float | None = None  # None: the controller file's rate
    wind: WindParams | None = None  # None: calm air (the paper's)


@dataclass(frozen=True, slots=True)
class RunParts:
    """What one run of the experiment flies: model, controller, the paper's reference, start state, rate."""

    model: Model
    controller: PaperPD | Cascade
    reference: WaypointReference
    x0: FloatArray  # at rest at the mission's start point
    controller_rate_hz: float


def parts(spec: RunSpec) -> RunParts:
    """``spec``'s files and overrides resolved into the pieces a flight needs (``run`` and the compiled
    ``batch.config_from_run`` fly the same ones)."""
    vehicle = load_vehicle(spec.vehicle)
    if spec.layout is not None:
        vehicle = dataclasses.replace(vehicle, frame=dataclasses.replace(vehicle.frame, layout=spec.layout))
    cparams = load_controller(spec.controller)
    if spec.mixer is not None:
        cparams = dataclasses.replace(cparams, mixer=spec.mixer)
    reference = paper_reference(spec.profile)
    start = reference(0.0)
    return RunParts(build_model(spec.model, vehicle, spec.options), build_controller(cparams, vehicle), reference,
                    hover_state(start.pos_ned, start.yaw_rad),
                    cparams.rate_hz if spec.controller_rate_hz is None else spec.controller_rate_hz)


def run(spec: RunSpec, progress: Callable[[float], None] | None = None) -> SimResult:
    """Fly ``spec`` through the paper's mission from rest at the start point."""
    p = parts(spec)
    wind = None if spec.wind is None or spec.wind.calm else WindField(spec.wind)
    return simulate(p.model, p.controller, p.reference, p.x0, PAPER_DURATION_S, dt_s=spec.dt_s,
                    controller_rate_hz=p.controller_rate_hz, progress=progress, wind=wind)


def paper_runs(controller1: str = "paper_pd", controller2: str = "sl_quadrotor_cascade",
               profile: str = "minjerk") -> list[RunSpec]:
    """The paper's four runs: Model 1 and Model 2 with arm l1 = 0.315 m and l2 = 1 m.

    By default each model flies with the controller the paper would have used: Model 1 with the
    paper's PD, Model 2 inside the toolbox's sl_quadrotor (its cascade and Control Mixer 4).
    """
    return [
        RunSpec(name=f"model{n}_{arm}", model=m, vehicle=f"paper_{arm}", controller=c,
                layout=None if m == "simple" else "plus", profile=profile)
        for arm in ("l1", "l2") for n, m, c in ((1, "simple", controller1), (2, "full", controller2))
    ]


def study_runs(profile: str = "minjerk") -> list[RunSpec]:
    """Runs that isolate what causes each of the paper's findings (docs/paper-reproduction.md)."""
    specs: list[RunSpec] = []
    for arm in ("l1", "l2"):
        def model2(name: str, controller: str, arm: str = arm, **kw: object) -> RunSpec:
            return RunSpec(name=f"{name}_{arm}", model="full", vehicle=f"paper_{arm}", layout="plus",
                           controller=controller, profile=profile, **kw)  # type: ignore[arg-type]

        specs += [
            model2("m2_paper_pd", "paper_pd"),
            model2("m2_paper_pd_noflap", "paper_pd", options=ModelOptions(flapping=False)),
            RunSpec(name=f"m1_paper_eq3_{arm}", model="simple", vehicle=f"paper_{arm}", controller="paper_pd",
                    mixer="paper_eq3", profile=profile),
            model2("m2_sl_cm4_noflap", "sl_quadrotor_cascade", options=ModelOptions(flapping=False)),
            model2("m2_sl_exact", "sl_quadrotor_cascade", mixer="exact"),
            model2("m2_sl_cm4_dt0.2ms", "sl_quadrotor_cascade", dt_s=2e-4),
            model2("m2_rvc3", "rvc3_cascade"),
        ]
    return specs
