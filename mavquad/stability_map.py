"""The arm-length x controller-rate stability map: the linear prediction beside simulated flights.

For each (arm length, controller rate) :func:`stability_map` linearises the loop at hover
(``mavquad.stability``) and flies it with the batched engine from a small perturbation of that
trim (``mavquad.batch``): a flight *holds* if it completes, never touches the mixer's clip and ends
closer to the trim than it started; otherwise the perturbation grew. ``python -m
mavquad.stability_map OUT.png`` draws the map for the toolbox cascade on Model 2 with Control
Mixer 4 and with the exact mixer (docs/stability.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavquad.batch import FlightConfig, pack, run
from mavquad.closed_loop import FlightSummary
from mavquad.control.controllers import Cascade, PaperPD, build_controller
from mavquad.control.reference import Setpoint, WaypointReference
from mavquad.models import Model, build_model
from mavquad.params import load_controller, load_vehicle
from mavquad.simulate import EndReason
from mavquad.stability import StabilityReport, analyse, controller_every, linearize, rk4_map
from mavquad.state import FloatArray

__all__ = ["BAND", "HOVER_SETPOINT", "PERTURBATION", "MapPoint", "boundary_arms", "build_loop", "flight_held",
           "fly_perturbed", "plot_map", "stability_map"]

HOVER_SETPOINT = Setpoint((0.0, 0.0, -10.0))  # 10 m up: the few-second flights never reach the ground
# initial offset from the trim: 1 cm in position, 1 mrad in each angle, 1 mrad/s in each rate; small enough that no
# stable flight reaches either mixer's clip (the yaw authority is the tightest: about 0.15 N m at hover)
PERTURBATION = np.array([0.01, 0.01, 0.01, 1e-3, 1e-3, 1e-3, 0.0, 0.0, 0.0, 1e-3, 1e-3, 1e-3])
BAND = 0.05  # a cell is near the boundary if a +-5 % change of the arm length or of the step flips the verdict


def build_loop(model: str, vehicle: str, controller: str, *, arm_m: float | None = None, layout: str | None = None,
               mixer: str | None = None) -> tuple[Model, PaperPD | Cascade]:
    """Model and controller from parameter files, with the arm length, frame layout and mixer replaced if given."""
    v = load_vehicle(vehicle)
    frame = v.frame
    if arm_m is not None:
        frame = dataclasses.replace(frame, arm_length_m=arm_m)
    if layout is not None:
        frame = dataclasses.replace(frame, layout=layout)
    v = dataclasses.replace(v, frame=frame)
    c = load_controller(controller)
    if mixer is not None:
        c = dataclasses.replace(c, mixer=mixer)
    return build_model(model, v), build_controller(c, v)


@dataclass(frozen=True, slots=True)
class MapPoint:
    """One cell of the map: the prediction, whether it sits near the boundary, and the flight's outcome if flown."""

    arm_m: float
    rate_hz: float  # 0: every physics step
    radius: float  # spectral radius of the RK4 map as flown (per controller period)
    predicted_stable: bool
    mode: tuple[str, ...]  # states of the least stable mode of that map (mavquad.stability.EigenSet.mode)
    near_boundary: bool  # a +-BAND change of the arm length or of the step flips the predicted verdict
    held: bool | None  # None: not flown


def flight_held(report: StabilityReport, summary: FlightSummary) -> bool:
    """A flight from the trim plus ``PERTURBATION`` held: completed, never at the clip, ended closer than it began."""
    assert summary.trajectory is not None
    final = np.abs(summary.trajectory.x[-1] - report.linearization.trim.x).max()
    return (summary.outcome is EndReason.COMPLETED and summary.saturated_s == 0.0
            and bool(final < np.abs(PERTURBATION).max()))


def fly_perturbed(loops: Sequence[tuple[Model, PaperPD | Cascade, StabilityReport]], rates_hz: Sequence[float],
                  dt_s: float, duration_s: float) -> list[bool]:
    """Fly each loop from its trim plus ``PERTURBATION`` in one batch; True where the flight held."""
    reference = WaypointReference(((0.0, HOVER_SETPOINT.pos_ned, HOVER_SETPOINT.yaw_rad),))
    configs = [FlightConfig(model=m, controller=c, reference=reference, x0=r.linearization.trim.x + PERTURBATION,
                            duration_s=duration_s, dt_s=dt_s, controller_rate_hz=rate, log_rate_hz=1.0)
               for (m, c, r), rate in zip(loops, rates_hz, strict=True)]
    result = run(pack(configs))
    return [flight_held(r, result.flight(i)) for i, (_, _, r) in enumerate(loops)]


def _radius(matrix: FloatArray) -> float:
    return float(np.abs(np.linalg.eigvals(matrix)).max())


def stability_map(arms_m: Sequence[float], rates_hz: Sequence[float], *, model: str = "full",
                  vehicle: str = "paper_l1", controller: str = "sl_quadrotor_cascade", layout: str | None = "plus",
                  mixer: str | None = None, dt_s: float = 2.5e-4, duration_s: float = 4.0,
                  fly: bool = True, band: bool = True) -> list[MapPoint]:
    """Predict (with ``band``, mark the cells near the boundary; with ``fly``, simulate) every (arm, rate) pair.

    Rate 0 = every physics step. Defaults: Model 2 with the toolbox's sl_quadrotor cascade in the
    paper's plus layout, physics at 0.25 ms so that 100 Hz to 2 kHz and every step (4 kHz) are
    distinct controller periods.
    """
    def loop(arm: float) -> tuple[Model, PaperPD | Cascade]:
        return build_loop(model, vehicle, controller, arm_m=arm, layout=layout, mixer=mixer)

    cells = [(arm, rate) for arm in arms_m for rate in rates_hz]
    loops = [(*loop(arm), analyse(*loop(arm), HOVER_SETPOINT, dt_s=dt_s, controller_rate_hz=rate))
             for arm, rate in cells]
    near = [False] * len(cells)
    if band:
        lins = {arm * f: linearize(*loop(arm * f), HOVER_SETPOINT) for arm in arms_m for f in (1 - BAND, 1 + BAND)}
        for i, ((arm, _), (_, _, r)) in enumerate(zip(cells, loops, strict=True)):
            radii = [_radius(rk4_map(lins[arm * f], dt_s, r.every)) for f in (1 - BAND, 1 + BAND)]
            radii += [_radius(rk4_map(r.linearization, dt_s * f, r.every)) for f in (1 - BAND, 1 + BAND)]
            near[i] = any((rho < 1.0) != r.rk4.stable for rho in radii)
    held: list[bool | None] = [None] * len(cells)
    if fly:
        held = list(fly_perturbed(loops, [rate for _, rate in cells], dt_s, duration_s))
    return [MapPoint(arm, rate, abs(r.rk4.critical), r.stable, r.rk4.mode, n, h)
            for (arm, rate), (_, _, r), n, h in zip(cells, loops, near, held, strict=True)]


def boundary_arms(points: Sequence[MapPoint], dt_s: float, *, model: str = "full", vehicle: str = "paper_l1",
                  controller: str = "sl_quadrotor_cascade", layout: str | None = "plus", mixer: str | None = None,
                  tol_m: float = 1e-3) -> dict[float, list[float]]:
    """Per rate, the arm lengths where the predicted verdict changes, bisected to ``tol_m`` between map cells.

    The keywords are those ``stability_map`` made the points with.
    """
    def stable(arm: float, rate: float) -> bool:
        m, c = build_loop(model, vehicle, controller, arm_m=arm, layout=layout, mixer=mixer)
        return analyse(m, c, HOVER_SETPOINT, dt_s=dt_s, controller_rate_hz=rate).stable

    crossings: dict[float, list[float]] = {}
    for rate in dict.fromkeys(p.rate_hz for p in points):
        row = sorted((p for p in points if p.rate_hz == rate), key=lambda p: p.arm_m)
        crossings[rate] = []
        for a, b in itertools.pairwise(row):
            if a.predicted_stable == b.predicted_stable:
                continue
            lo, hi = a.arm_m, b.arm_m
            while hi - lo > tol_m:
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if stable(mid, rate) == a.predicted_stable else (lo, mid)
            crossings[rate].append((lo + hi) / 2)
    return crossings


def _rate_label(rate_hz: float, dt_s: float) -> str:
    every = controller_every(dt_s, rate_hz)
    return f"every step\n({1 / dt_s:.0f} Hz)" if rate_hz <= 0 else f"{rate_hz:g} Hz\n({every} steps)"


def plot_map(path: Path, panels: Sequence[tuple[str, list[MapPoint], dict[float, list[float]]]], dt_s: float,
             title: str) -> Path:
    """Each panel (title, points, boundary arms per rate): the predicted verdict shaded per rate, the boundary as
    a bar at each crossing, the simulated flights as markers; the paper's arm lengths dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {True: "#cfe3f3", False: "#f6cdc6"}
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.4), sharey=True, squeeze=False)
    for ax, (name, points, crossings) in zip(axes[0], panels, strict=True):
        rates = sorted({p.rate_hz for p in points}, key=lambda r: (r <= 0, r))
        arms = sorted({p.arm_m for p in points})
        lo, hi = arms[0] - 0.03, arms[-1] + 0.03
        for y, rate in enumerate(rates):
            row = sorted((p for p in points if p.rate_hz == rate), key=lambda p: p.arm_m)
            edges = [lo, *crossings[rate], hi]
            verdict = row[0].predicted_stable
            for a, b in itertools.pairwise(edges):
                ax.fill_between([a, b], y - 0.5, y + 0.5, color=colours[verdict], lw=0)
                verdict = not verdict
            for x in crossings[rate]:
                ax.plot([x, x], [y - 0.5, y + 0.5], color="k", lw=2.5)
                ax.annotate(f"{x:.2f}", (x, y + 0.5), textcoords="offset points", xytext=(3, -10), fontsize=7)
            for p in row:
                if p.held:
                    ax.scatter(p.arm_m, y, marker="o", s=36, facecolors="white", edgecolors="k", zorder=3)
                else:
                    ax.scatter(p.arm_m, y, marker="x", s=36, color="k", zorder=3)
        for arm, label in ((0.315, "l1"), (1.0, "l2")):
            ax.axvline(arm, color="0.4", ls=":", lw=1)
            ax.text(arm, len(rates) - 0.45, label, ha="center", va="bottom", fontsize=8, color="0.3")
        ax.set_xlim(lo, hi)
        ax.set_ylim(-0.5, len(rates) - 0.5)
        ax.set_yticks(range(len(rates)), [_rate_label(r, dt_s) for r in rates])
        ax.set_xlabel("arm length d (m)")
        ax.set_title(name, pad=14)
    axes[0][0].set_ylabel("controller rate (held over RK4 steps)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[True], label="predicted stable (|z| < 1)"),
               plt.Rectangle((0, 0), 1, 1, color=colours[False], label="predicted unstable"),
               plt.Line2D([], [], color="k", lw=2.5, label="predicted boundary |z| = 1 (m)"),
               plt.Line2D([], [], marker="o", ls="", mfc="white", mec="k", label="flight held"),
               plt.Line2D([], [], marker="x", ls="", color="k", label="perturbation grew")]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False, bbox_to_anchor=(0.5, -0.04))
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Draw docs/img/stability_map.png (or OUT): Model 2 + sl_quadrotor cascade, CM4 and exact mixer."""
    parser = argparse.ArgumentParser(prog="python -m mavquad.stability_map", description=main.__doc__)
    parser.add_argument("out", type=Path, nargs="?", default=Path("docs/img/stability_map.png"))
    parser.add_argument("--dt", type=float, default=2.5e-4, help="physics step, s")
    parser.add_argument("--duration", type=float, default=4.0, help="each flight, s")
    args = parser.parse_args(argv)
    rates = [100.0, 250.0, 500.0, 1000.0, 2000.0, 0.0]
    arms = [0.2, 0.25, 0.315, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.35, 1.5]
    panels = []
    for mixer, name in (("matlab_cm4", "Control Mixer 4"), ("exact", "exact mixer")):
        points = stability_map(arms, rates, mixer=mixer, dt_s=args.dt, duration_s=args.duration)
        crossings = boundary_arms(points, args.dt, mixer=mixer)
        agree = sum(p.held == p.predicted_stable for p in points)
        near = sum(p.near_boundary for p in points)
        print(f"{mixer}: {agree}/{len(points)} flights agree with the prediction ({near} cells in the band); "
              "boundary (m): " + ", ".join(f"{r:g} Hz: {[round(x, 3) for x in c]}" for r, c in crossings.items()))
        panels.append((name, points, crossings))
    title = f"Model 2 (plus), sl_quadrotor cascade, RK4 at {args.dt * 1e3:g} ms: linear boundary and flights"
    print(f"wrote {plot_map(args.out, panels, args.dt, title)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
