"""mavquad: a simulated quadrotor (the paper's two models) that speaks MAVLink 2.

The numerical API lives here; it imports no networking (the MAVLink layer is ``mavquad.mavlink``
and is loaded only by ``mavquad sim``). The compiled flight (``fly``) and the linear analysis
(``linearize``) load on first use, so that the vehicle does not pay for them at start.
"""

import importlib

from mavquad.control.controllers import Cascade, PaperPD, build_controller
from mavquad.control.mixer import Mixer, build_mixer
from mavquad.control.reference import Setpoint, WaypointReference, paper_reference
from mavquad.models import Model, ModelOptions, build_model
from mavquad.params import ControllerParams, ParamsError, VehicleParams, load_controller, load_vehicle
from mavquad.simulate import ContactLimits, EndReason, Flight, SimResult, simulate
from mavquad.state import from_rtb, hover_state, to_paper_frame, to_rtb

__version__ = "0.1.0"

_LAZY = {"FlightSummary": "mavquad.closed_loop", "fly": "mavquad.closed_loop", "linearize": "mavquad.stability"}


def __getattr__(name: str) -> object:
    """The lazily loaded part of the API (PEP 562)."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mavquad' has no attribute {name!r}")

__all__ = [
    "Cascade",
    "ContactLimits",
    "ControllerParams",
    "EndReason",
    "Flight",
    "FlightSummary",
    "Mixer",
    "Model",
    "ModelOptions",
    "PaperPD",
    "ParamsError",
    "Setpoint",
    "SimResult",
    "VehicleParams",
    "WaypointReference",
    "__version__",
    "build_controller",
    "build_mixer",
    "build_model",
    "fly",
    "from_rtb",
    "hover_state",
    "linearize",
    "load_controller",
    "load_vehicle",
    "paper_reference",
    "simulate",
    "to_paper_frame",
    "to_rtb",
]
