"""Many flights in one compiled call: per-flight parameters in, one summary row per flight out.

A batch is data. :func:`pack` turns a list of :class:`FlightConfig` (what ``fly`` takes, one per
flight) into a :class:`Batch`, a set of arrays with one row per flight: model kind and plant
vector, control law and constant vector (gains and mixer), reference knots and profile, initial
state, step, controller period, duration in ticks, contact limits, log rate. :func:`run` flies
every row with ``closed_loop.fly_packed``, the single-flight compiled loop, optionally spread over
cores (``prange``), and returns a structured array of summaries (``SUMMARY_DTYPE``, the fields of
``FlightSummary``); trajectories are kept only for the flights that asked for a log, so memory
does not grow with the flights' length.

:func:`advance_batch` is the fleet's piece: N vehicles' states advanced by n physics steps with
their rotor commands held, ``models.kernels.advance`` once per vehicle in one compiled call.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
import numpy.typing as npt
from numba import njit, prange

from mavquad.closed_loop import (
    END_REASONS,
    KNOT_COLS,
    KNOT_T,
    LAW_CASCADE,
    LAW_PAPER_PD,
    LOG_COLS,
    N_K,
    N_SUMMARY,
    PROFILES,
    S_END_TIME,
    S_OUTCOME,
    SUMMARY_FIELDS,
    FlightSummary,
    fly_packed,
    log_rows,
    pack_flight,
    trajectory_from_log,
)
from mavquad.control.controllers import Cascade, PaperPD
from mavquad.control.reference import WaypointReference
from mavquad.experiment import PAPER_DURATION_S, RunSpec, parts
from mavquad.models import Model
from mavquad.models import kernels as mk
from mavquad.simulate import ContactLimits, SimResult
from mavquad.state import N_STATES, FloatArray

__all__ = ["SUMMARY_DTYPE", "Batch", "BatchResult", "FlightConfig", "advance_batch", "config_from_run", "pack",
           "run"]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

SUMMARY_DTYPE = np.dtype([(SUMMARY_FIELDS[S_OUTCOME], np.int8)]
                         + [(name, np.float64) for name in SUMMARY_FIELDS[S_END_TIME:]])


@dataclass(frozen=True, slots=True, kw_only=True)
class FlightConfig:
    """One flight of a batch: ``closed_loop.fly``'s arguments as data."""

    model: Model
    controller: PaperPD | Cascade
    reference: WaypointReference
    x0: FloatArray
    duration_s: float
    dt_s: float = 1e-3
    controller_rate_hz: float = 0.0  # 0: every physics step
    limits: ContactLimits = field(default_factory=ContactLimits)
    log_rate_hz: float | None = None  # keep this flight's trajectory at this rate


# Batch's per-flight arrays: name -> (dtype, shape after the flight axis); the compiled runner takes them in this order
_COLUMNS: dict[str, tuple[type, tuple[int, ...]]] = {
    "kind": (np.int64, ()), "plant": (np.float64, (mk.N_PLANT,)), "law": (np.int64, ()),
    "k": (np.float64, (N_K,)), "knots": (np.float64, (-1, KNOT_COLS)), "n_knots": (np.int64, ()),
    "profile": (np.int64, ()), "x0": (np.float64, (N_STATES,)), "dt": (np.float64, ()), "every": (np.int64, ()),
    "n_ticks": (np.int64, ()), "contact": (np.float64, (4,)), "log_every": (np.int64, ()),
}


@dataclass(frozen=True, slots=True)
class Batch:
    """N flights as arrays, one row each (``closed_loop.PackedFlight``'s fields stacked).

    ``knots`` is padded to the longest reference (``n_knots`` says how many rows count); ``k`` to
    the longest constant vector. ``log_every`` 0 keeps no trajectory. ``pack`` builds it; a sweep
    may also fill or vary the arrays directly (shapes and dtypes are checked here).
    """

    kind: IntArray
    plant: FloatArray
    law: IntArray
    k: FloatArray
    knots: FloatArray
    n_knots: IntArray
    profile: IntArray
    x0: FloatArray
    dt: FloatArray
    every: IntArray
    n_ticks: IntArray
    contact: FloatArray
    log_every: IntArray

    def __post_init__(self) -> None:
        n = len(self.kind)
        for name, (dtype, tail) in _COLUMNS.items():
            a: np.ndarray = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            if a.ndim != 1 + len(tail) or a.shape[0] != n or any(t not in (-1, s) for t, s in zip(tail, a.shape[1:],
                                                                                                   strict=True)):
                raise ValueError(f"Batch.{name}: expected shape ({n}, {', '.join(map(str, tail))}), got {a.shape}")
            object.__setattr__(self, name, a)
        if n and (self.n_knots.min() < 1 or self.n_knots.max() > self.knots.shape[1]):
            raise ValueError("Batch.n_knots: each flight needs 1 to knots.shape[1] knots")
        later = np.arange(1, self.knots.shape[1]) < self.n_knots[:, None]  # knot j > 0 of each flight, if it counts
        for name, bad in (("kind", ~np.isin(self.kind, (mk.MODEL_SIMPLE, mk.MODEL_FULL))),
                          ("law", ~np.isin(self.law, (LAW_PAPER_PD, LAW_CASCADE))),
                          ("profile", (self.profile < 0) | (self.profile >= len(PROFILES))),
                          ("dt", ~(np.isfinite(self.dt) & (self.dt > 0))), ("every", self.every < 1),
                          ("n_ticks", self.n_ticks < 0), ("log_every", self.log_every < 0),
                          ("x0", ~np.all(np.isfinite(self.x0), axis=1)),
                          ("knots", np.any(later & ~(np.diff(self.knots[:, :, KNOT_T], axis=1) > 0), axis=1))):
            if np.any(bad):
                raise ValueError(f"Batch.{name}: invalid in flight {int(np.flatnonzero(bad)[0])}")

    def __len__(self) -> int:
        return len(self.kind)

    def select(self, rows: slice | npt.ArrayLike) -> Batch:
        """The flights ``rows`` (a slice, indices or a mask) as a batch of their own: a task's chunk."""
        return Batch(**{name: getattr(self, name)[rows] for name in _COLUMNS})

    def steps(self) -> IntArray:
        """Physics steps each flight takes if it completes."""
        return self.n_ticks * self.every

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, name) for name in _COLUMNS)


def pack(configs: Sequence[FlightConfig]) -> Batch:
    """Check and pack each configuration (``closed_loop.pack_flight``) and stack them into a batch."""
    flights = [pack_flight(c.model, c.controller, c.reference, c.x0, c.duration_s, dt_s=c.dt_s,
                           controller_rate_hz=c.controller_rate_hz, limits=c.limits, log_rate_hz=c.log_rate_hz)
               for c in configs]
    n = len(flights)
    n_knots = np.array([len(f.knots) for f in flights], dtype=np.int64)
    knots = np.zeros((n, int(n_knots.max()) if n else 1, KNOT_COLS))
    k = np.zeros((n, N_K))
    for i, f in enumerate(flights):
        knots[i, :n_knots[i]] = f.knots
        knots[i, n_knots[i]:] = f.knots[-1]  # padding: never read
        k[i, :len(f.k)] = f.k
    return Batch(
        kind=np.array([f.kind for f in flights], dtype=np.int64),
        plant=np.array([f.plant for f in flights]).reshape(n, mk.N_PLANT),
        law=np.array([f.law for f in flights], dtype=np.int64), k=k, knots=knots, n_knots=n_knots,
        profile=np.array([f.profile for f in flights], dtype=np.int64),
        x0=np.array([f.x0 for f in flights]).reshape(n, N_STATES),
        dt=np.array([f.dt for f in flights], dtype=np.float64),
        every=np.array([f.every for f in flights], dtype=np.int64),
        n_ticks=np.array([f.n_ticks for f in flights], dtype=np.int64),
        contact=np.array([f.contact for f in flights]).reshape(n, 4),
        log_every=np.array([f.log_every for f in flights], dtype=np.int64))


@njit(cache=True)
def _fly_row(i: int, a: tuple, log: np.ndarray, offsets: np.ndarray, summary: np.ndarray,  # type: ignore[type-arg]
             rows: np.ndarray) -> None:
    """Fly row ``i`` of the batch arrays ``a`` (``_COLUMNS`` order) into its summary row and log slice."""
    kind, plant, law, k, knots, n_knots, profile, x0, dt, every, n_ticks, contact, log_every = a
    rows[i] = fly_packed(kind[i], plant[i], law[i], k[i], knots[i], n_knots[i], profile[i], x0[i], dt[i], every[i],
                         n_ticks[i], contact[i], log_every[i], log[offsets[i]:offsets[i + 1]], summary[i])


@njit(cache=True)
def _run_serial(a: tuple, log: np.ndarray, offsets: np.ndarray, summary: np.ndarray,  # type: ignore[type-arg]
                rows: np.ndarray) -> None:
    """Every row, one after the other, on the calling thread."""
    for i in range(len(summary)):
        _fly_row(i, a, log, offsets, summary, rows)


@njit(cache=True, parallel=True)
def _run_parallel(a: tuple, log: np.ndarray, offsets: np.ndarray, summary: np.ndarray,  # type: ignore[type-arg]
                  rows: np.ndarray) -> None:
    """Every row, spread over numba's threads (each row is independent)."""
    for i in prange(len(summary)):
        _fly_row(i, a, log, offsets, summary, rows)


@dataclass(frozen=True, slots=True)
class BatchResult:
    """A batch's outcome: one summary row per flight, and the trajectories of the flights that logged."""

    summary: np.ndarray  # structured, SUMMARY_DTYPE, (N,)
    trajectories: dict[int, SimResult]  # flight index -> its log

    def __len__(self) -> int:
        return len(self.summary)

    def flight(self, i: int) -> FlightSummary:
        """Flight ``i`` as ``closed_loop.fly`` returns it."""
        return FlightSummary.from_row(self.summary[i], self.trajectories.get(i))


def run(batch: Batch, *, parallel: bool = True) -> BatchResult:
    """Fly every flight of ``batch``; ``parallel`` spreads flights over numba's threads.

    Use ``parallel=False`` inside worker threads of another pool (numba's default threading layer
    takes one caller at a time) or to measure one core.
    """
    n = len(batch)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(log_rows(batch.n_ticks, batch.log_every), out=offsets[1:])
    log = np.empty((int(offsets[-1]), LOG_COLS))
    summary = np.empty((n, N_SUMMARY))
    rows = np.zeros(n, dtype=np.int64)
    if parallel and n > 1:
        with numba.parallel_chunksize(max(1, n // (8 * numba.get_num_threads()))):  # flights differ in length
            _run_parallel(batch._arrays(), log, offsets, summary, rows)
    else:
        _run_serial(batch._arrays(), log, offsets, summary, rows)
    table = np.empty(n, dtype=SUMMARY_DTYPE)
    for j, name in enumerate(SUMMARY_FIELDS):
        table[name] = summary[:, j]
    trajectories = {int(i): trajectory_from_log(log[offsets[i]:offsets[i] + rows[i]], END_REASONS[table["outcome"][i]],
                                                float(table["end_time_s"][i]))
                    for i in np.flatnonzero(batch.log_every)}
    return BatchResult(table, trajectories)


def config_from_run(spec: RunSpec, **changes: object) -> FlightConfig:
    """The flight ``experiment.run(spec)`` simulates (the paper's mission from rest at its start), as a config.

    ``changes`` replace config fields (e.g. ``x0``, ``log_rate_hz``). A compiled flight holds the air
    still, so a spec with wind is refused (``experiment.run`` flies it).
    """
    if spec.wind is not None and not spec.wind.calm:
        raise ValueError(f"{spec.name}: compiled flights have no wind; fly it with experiment.run")
    p = parts(spec)
    config = FlightConfig(model=p.model, controller=p.controller, reference=p.reference, x0=p.x0,
                          duration_s=PAPER_DURATION_S, dt_s=spec.dt_s, controller_rate_hz=p.controller_rate_hz)
    return dataclasses.replace(config, **changes)  # type: ignore[arg-type]


@njit(cache=True)
def _advance_all(kind: np.ndarray, x: np.ndarray, w: np.ndarray, plants: np.ndarray, dt: float, n: int,
                 on_ground: np.ndarray, contact: np.ndarray, x_out: np.ndarray, taken: np.ndarray,
                 status: np.ndarray, ground_out: np.ndarray) -> None:
    for i in range(len(kind)):
        xi, steps, code, ground = mk.advance(kind[i], x[i], w[i], plants[i], dt, n, on_ground[i], contact[i])
        x_out[i] = xi
        taken[i] = steps
        status[i] = code
        ground_out[i] = ground


def advance_batch(kind: int | IntArray, x: FloatArray, w: FloatArray, plants: FloatArray, dt: float, n: int,
                  on_ground: bool | BoolArray, contact: FloatArray) -> tuple[FloatArray, IntArray, IntArray, BoolArray]:
    """Advance N vehicles by up to ``n`` RK4 steps of ``dt`` s, each with its rotor speeds held.

    ``models.kernels.advance`` per vehicle (ground contact, crash checks, early stop), all in one
    compiled call. ``x`` (N, 12) states, ``w`` (N, 4) signed rotor speeds (rad/s); ``kind``,
    ``plants`` (N_PLANT or N x N_PLANT), ``on_ground`` and ``contact`` (4 or N x 4) are per
    vehicle or shared. Returns new states, steps taken, status (``STATUS_*``) and on-ground flags.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    count = x.shape[0]
    if x.shape != (count, N_STATES):
        raise ValueError(f"x must be (N, {N_STATES}), got {x.shape}")

    def per_vehicle(a: object, dtype: type, tail: tuple[int, ...]) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=dtype), (count, *tail)))

    x_out = np.empty_like(x)
    taken = np.empty(count, dtype=np.int64)
    status = np.empty(count, dtype=np.int64)
    ground = np.empty(count, dtype=np.bool_)
    _advance_all(per_vehicle(kind, np.int64, ()), x, per_vehicle(w, np.float64, (4,)),
                 per_vehicle(plants, np.float64, (mk.N_PLANT,)), float(dt), int(n),
                 per_vehicle(on_ground, np.bool_, ()), per_vehicle(contact, np.float64, (4,)), x_out, taken, status,
                 ground)
    return x_out, taken, status, ground
