"""Plausibility and cost of the realism parts (issue 11, items 4 and 6): wind, sensor noise, estimator.

Run by hand, never in CI (the cost figures depend on the machine):

    python benchmarks/realism_study.py [--quick] [--cost] [--table FILE]

Plausibility: Model 1 (``simple``) and Model 2 (``full``), rtb_quadrotor, paper_pd at 250 Hz, fly the paper's
mission in-process (``Autopilot.tick``, no MAVLink) to landing, in calm air, light turbulence (3 m/s from
270 deg, SIM_WIND_TURB 1.5) and moderate (6 m/s, 3.0), on the estimator (``estimation=True``) and on exact
sensors, 3 seeds each. Model 1 is given the rotor drag K_r that Model 2's flapping produces near hover
(its K1 = K2 = K_r, ``[vehicle.drag] linear_n_s_per_m``); with the paper's K = 0 it would feel no wind.
Recorded at 25 Hz: truth, estimate, the navigator's setpoint, rotor speeds; rotor activity is taken from
every 125 Hz outer period. A second flight per case hovers 20 s at 1.5 m for the spread of |w| in hover.
Figures go to docs/img/realism_*.png, the table to stdout and to ``--table`` (default
benchmarks/realism_study.md).

``--cost``: simulated seconds per CPU second of an Autopilot flying 60 s (take-off to 5 m, a 20 m square
at MPC_XY_CRUISE, hold) with nothing on, a steady wind, Dryden turbulence, noise + estimator, all on; each
part's cost in CPU us per simulated second is its configuration minus "nothing" in the same round; 3 rounds,
medians. ``time.process_time`` of this process only (one core), no MAVLink.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavquad.autopilot.mission import MissionItem, Nav
from mavquad.autopilot.modes import MissionState, Mode
from mavquad.autopilot.vehicle import Autopilot
from mavquad.models import rotor_drag_n_s_per_m
from mavquad.params import ControllerParams, VehicleParams, load_controller, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
MODELS = {"M1": "simple", "M2": "full"}
AIRS = {"calm": (0.0, 270.0, 0.0), "light": (3.0, 270.0, 1.5), "moderate": (6.0, 270.0, 3.0)}  # SPD, DIR, TURB
SENSORS = {"est": True, "exact": False}
SEEDS = (0, 1, 2)
LOG_HZ = 25.0
MISSION_TIMEOUT_S = 120.0
HOVER_S = 20.0  # the hover flight; |w| spread over its last 15 s
# the paper's mission (gcs_scripts/mission_files.py paper_mission): (north, east, up) m, compass heading deg
PAPER_POINTS = (((1.5, 1.5, 1.5), 0.0), ((5.0, -3.0, 3.0), 45.0), ((0.0, 0.0, 0.5), 90.0))
PAPER_SPEED_M_S, PAPER_ACCEPT_M, PAPER_HOLD_S = 2.0, 0.5, 0.5


def paper_items() -> list[MissionItem]:
    """The paper's mission as the autopilot's items: take off to 1.5 m, 2 m/s, three waypoints, land at (0, 0)."""
    items = [MissionItem(seq=0, nav=Nav.TAKEOFF, target_ned=(0.0, 0.0, -PAPER_POINTS[0][0][2])),
             MissionItem(seq=1, nav=Nav.CHANGE_SPEED, speed_m_s=PAPER_SPEED_M_S)]
    for (n, e, up), heading in PAPER_POINTS:
        items.append(MissionItem(seq=len(items), nav=Nav.WAYPOINT, target_ned=(n, e, -up), hold_s=PAPER_HOLD_S,
                                 acceptance_radius_m=PAPER_ACCEPT_M, yaw_rad=math.radians(heading)))
    items.append(MissionItem(seq=len(items), nav=Nav.LAND, target_ned=(0.0, 0.0, 0.0),
                             yaw_rad=math.radians(PAPER_POINTS[-1][1])))
    return items


def airframe(model: str) -> tuple[VehicleParams, ControllerParams]:
    """rtb_quadrotor and paper_pd at 250 Hz; Model 1 with K1 = K2 = Model 2's rotor drag K_r."""
    vehicle = load_vehicle("rtb_quadrotor")
    if model == "simple":
        k = rotor_drag_n_s_per_m(vehicle)
        k3 = vehicle.drag.linear_n_s_per_m[2]
        vehicle = dataclasses.replace(vehicle, drag=dataclasses.replace(vehicle.drag, linear_n_s_per_m=(k, k, k3)))
    return vehicle, dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0)


def make(model: str, air: tuple[float, float, float], estimation: bool, seed: int) -> Autopilot:
    vehicle, controller = airframe(model)
    ap = Autopilot(vehicle, controller, model, seed=seed, estimation=estimation)
    for name, value in zip(("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"), air, strict=True):
        ap.set_param(name, value)
    return ap


# ----------------------------------------------------------------- attitude
def rotation(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler (n, 3) -> rotation matrices (n, 3, 3), body FRD to world NED (mavquad.state)."""
    phi, theta, psi = euler[:, 0], euler[:, 1], euler[:, 2]
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.stack([np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], -1),
                     np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], -1),
                     np.stack([-st, ct * sf, ct * cf], -1)], -2)


def attitude_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of the rotation between two attitudes (n,), deg."""
    trace = np.einsum("nij,nij->n", rotation(a), rotation(b))  # trace(Ra^T Rb)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


# ----------------------------------------------------------------- one flight
@dataclass
class Flight:
    """One mission flight, sampled at LOG_HZ, and the figures of merit computed from it."""

    t: np.ndarray
    truth: np.ndarray  # (n, 12)
    est: np.ndarray  # (n, 12)
    sp: np.ndarray  # (n, 3) the navigator's position setpoint
    w: np.ndarray  # (n, 4) signed rotor speeds, rad/s
    air: np.ndarray  # (n,) in the air
    wdot_rms: float  # RMS d|w|/dt over every outer period in the air, rad/s^2
    wdot_median: float  # median |d|w|/dt| of the same samples (the spikes of the manoeuvres left out), rad/s^2
    mission_s: float
    outcome: str
    hover_w_std: float = math.nan
    hover_est_err: tuple[float, float] = (math.nan, math.nan)  # RMS position (m), attitude (deg) in the hover

    def pos_err(self) -> np.ndarray:
        return np.linalg.norm(self.est[:, :3] - self.truth[:, :3], axis=1)

    def att_err(self) -> np.ndarray:
        return attitude_error_deg(self.est[:, 3:6], self.truth[:, 3:6])

    def track_err(self) -> np.ndarray:
        return np.linalg.norm(self.truth[self.air, :3] - self.sp[self.air], axis=1)


def fly_mission(ap: Autopilot) -> Flight:
    """Fly the paper's mission from arming to the disarm after landing (or a crash, or the timeout)."""
    ap.set_mission(paper_items())
    assert ap.arm().ok and ap.start_mission().ok
    every = max(1, round(1.0 / (LOG_HZ * ap.tick_s)))
    t0, k = ap.t_s, 0
    rows: list[list[float]] = []
    w_prev, wdots = np.abs(ap.flight.w), []
    while ap.armed and ap.crashed is None and ap.t_s - t0 < MISSION_TIMEOUT_S:
        ap.tick()
        w = np.abs(ap.flight.w)
        if ap.in_air:
            wdots.append((w - w_prev) / ap.tick_s)
        w_prev = w
        if k % every == 0:
            sp = getattr(ap.setpoint, "pos_ned", (math.nan,) * 3)
            rows.append([ap.t_s - t0, *ap.truth, *ap.x, *sp, *ap.flight.w, float(ap.in_air)])
        k += 1
    if ap.crashed is not None:
        outcome = f"crash ({ap.crashed.value})"
    elif ap.armed:
        outcome = "timeout"
    else:
        miss = math.hypot(ap.truth[0], ap.truth[1])
        outcome = "landed" if ap.mission_state is MissionState.COMPLETE and miss < 1.0 else f"landed {miss:.1f} m off"
    a, wd = np.array(rows), np.abs(np.array(wdots))
    return Flight(t=a[:, 0], truth=a[:, 1:13], est=a[:, 13:25], sp=a[:, 25:28], w=a[:, 28:32], air=a[:, 32] > 0,
                  wdot_rms=rms(wd), wdot_median=float(np.median(wd)), mission_s=ap.t_s - t0, outcome=outcome)


def hover(ap: Autopilot) -> tuple[float, tuple[float, float]]:
    """Take off to 1.5 m and hover HOVER_S. Over the last 15 s: the std of each rotor's |w|, mean of the four
    (rad/s), and the RMS estimate error (position m, attitude deg)."""
    assert ap.arm().ok and ap.takeoff(1.5).ok
    while ap.mode is Mode.TAKEOFF and ap.crashed is None:
        ap.tick()
    ws, est, truth = [], [], []
    for i in range(round(HOVER_S / ap.tick_s)):
        ap.tick()
        if i * ap.tick_s >= HOVER_S - 15.0:
            ws.append(np.abs(ap.flight.w))
            est.append(ap.x.copy())
            truth.append(ap.truth.copy())
    e, t = np.array(est), np.array(truth)
    errors = rms(np.linalg.norm(e[:, :3] - t[:, :3], axis=1)), rms(attitude_error_deg(e[:, 3:6], t[:, 3:6]))
    return float(np.mean(np.std(np.array(ws), axis=0))), errors


Air = dict[str, tuple[float, float, float]]
Key = tuple[str, str, str, int]


def study(seeds: tuple[int, ...], airs: Air) -> dict[Key, Flight]:
    flights = {}
    total = len(MODELS) * len(airs) * len(SENSORS) * len(seeds)
    for m, model in MODELS.items():
        for a, air in airs.items():
            for s, est in SENSORS.items():
                for seed in seeds:
                    t0 = time.process_time()
                    f = fly_mission(make(model, air, est, seed))
                    f.hover_w_std, f.hover_est_err = hover(make(model, air, est, seed))
                    flights[m, a, s, seed] = f
                    print(f"[{len(flights)}/{total}] {m} {a:8s} {s:5s} seed {seed}: {f.outcome}, "
                          f"{f.mission_s:.1f} s, tracking RMS {rms(f.track_err()):.3f} m "
                          f"({time.process_time() - t0:.1f} s CPU)", flush=True)
    return flights


def rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else math.nan


def model_difference(f1: Flight, f2: Flight) -> float:
    """RMS over time of |p1(t) - p2(t)| of the true positions, the shorter run held at its landing point (m)."""
    n = max(len(f1.t), len(f2.t))
    p1 = np.pad(f1.truth[:, :3], ((0, n - len(f1.t)), (0, 0)), mode="edge")
    p2 = np.pad(f2.truth[:, :3], ((0, n - len(f2.t)), (0, 0)), mode="edge")
    return rms(np.linalg.norm(p1 - p2, axis=1))


# ----------------------------------------------------------------- table
def table(flights: dict[Key, Flight], seeds: tuple[int, ...], airs: Air) -> str:
    """Per case: means over the seeds of the RMS figures, maxima of the max figures."""
    head = ("| model | air | sensors | est. pos RMS / max (m) | est. att RMS / max (deg) | tracking RMS / max (m) "
            "| d\\|w\\|/dt RMS / median (rad/s²) | hover: std \\|w\\| (rad/s), est. err pos (m) / att (deg) "
            "| mission (s) | outcome |")
    lines = [head, "|" + "---|" * 10]
    for m in MODELS:
        for a in airs:
            for s in SENSORS:
                fs = [flights[m, a, s, seed] for seed in seeds]
                pe = [f.pos_err() for f in fs]
                ae = [f.att_err() for f in fs]
                te = [f.track_err() for f in fs]
                outcomes = sorted({f.outcome for f in fs})
                lines.append(
                    f"| {m} | {a} | {s} | {np.mean([rms(e) for e in pe]):.3f} / {max(e.max() for e in pe):.3f} "
                    f"| {np.mean([rms(e) for e in ae]):.2f} / {max(e.max() for e in ae):.2f} "
                    f"| {np.mean([rms(e) for e in te]):.3f} / {max(e.max() for e in te):.3f} "
                    f"| {np.mean([f.wdot_rms for f in fs]):.0f} / {np.mean([f.wdot_median for f in fs]):.0f} "
                    f"| {np.mean([f.hover_w_std for f in fs]):.2f}, {np.mean([f.hover_est_err[0] for f in fs]):.3f} / "
                    f"{np.mean([f.hover_est_err[1] for f in fs]):.2f} "
                    f"| {np.mean([f.mission_s for f in fs]):.1f} | {', '.join(outcomes)} ({len(fs)}) |")
    lines += ["", "Model 1 vs Model 2: RMS over time of the distance between their true positions (m), "
              "mean over the seeds (same seed: same turbulence and sensor streams)", "",
              "| air | " + " | ".join(SENSORS) + " |", "|---|" + "---|" * len(SENSORS)]
    for a in airs:
        cells = [np.mean([model_difference(flights["M1", a, s, seed], flights["M2", a, s, seed]) for seed in seeds])
                 for s in SENSORS]
        lines.append(f"| {a} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------- figures
def figures(flights: dict[Key, Flight], seeds: tuple[int, ...], airs: Air) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seed = seeds[0]
    colors = {"M1": "tab:blue", "M2": "tab:red"}
    out = []

    fig, axes = plt.subplots(1, len(airs), figsize=(4.2 * len(airs), 4.4), squeeze=False)
    for ax, a in zip(axes[0], airs, strict=True):
        for m in MODELS:
            for s, style in (("est", "-"), ("exact", ":")):
                f = flights[m, a, s, seed]
                ax.plot(f.truth[:, 1], f.truth[:, 0], style, color=colors[m], lw=1.2, label=f"{m} {s}")
        ax.plot([p[0][1] for p in PAPER_POINTS], [p[0][0] for p in PAPER_POINTS], "k+", ms=10)
        ax.set_title(f"{a} (true path, seed {seed})")
        ax.set_xlabel("East (m)")
        ax.set_aspect("equal", "datalim")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("North (m)")
    axes[0][0].legend(fontsize=8)
    out.append(_save(fig, "realism_trajectories.png"))

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for a, color in zip(airs, ("tab:green", "tab:orange", "tab:purple"), strict=False):
        for m, style in (("M1", ":"), ("M2", "-")):
            f = flights[m, a, "est", seed]
            axes[0].plot(f.t, f.pos_err(), style, color=color, lw=1, label=f"{m} {a}")
            axes[1].plot(f.t, f.att_err(), style, color=color, lw=1)
    axes[0].set_ylabel("|p_est - p_true| (m)")
    axes[1].set_ylabel("attitude error (deg)")
    axes[1].set_xlabel("time since arming (s)")
    axes[0].set_title(f"Estimate error, paper mission, seed {seed}")
    axes[0].legend(fontsize=8, ncol=3)
    for ax in axes:
        ax.grid(alpha=0.3)
    out.append(_save(fig, "realism_estimate_error.png"))

    fig, axes = plt.subplots(len(airs), 2, figsize=(10, 2.4 * len(airs)), sharex=True, squeeze=False)
    for row, a in zip(axes, airs, strict=True):
        for ax, m in zip(row, MODELS, strict=True):
            f = flights[m, a, "est", seed]
            ax.plot(f.t, np.abs(f.w), lw=0.8)
            ax.set_title(f"{m}, {a}, estimator on", fontsize=9)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("|w| (rad/s)")
    axes[-1][0].set_xlabel("time since arming (s)")
    axes[-1][1].set_xlabel("time since arming (s)")
    out.append(_save(fig, "realism_rotor_speeds.png"))

    fig, ax = plt.subplots(figsize=(8, 3.8))
    keys = [(m, s) for m in MODELS for s in SENSORS]
    width = 0.8 / len(keys)
    for j, (m, s) in enumerate(keys):
        vals = [np.mean([rms(flights[m, a, s, sd].track_err()) for sd in seeds]) for a in airs]
        tops = [max(flights[m, a, s, sd].track_err().max() for sd in seeds) for a in airs]
        x = np.arange(len(airs)) + (j - (len(keys) - 1) / 2) * width
        ax.bar(x, vals, width, color=colors[m], alpha=1.0 if s == "est" else 0.45, label=f"{m} {s} (RMS)")
        ax.plot(x, tops, "k_", ms=12)
    ax.set_xticks(np.arange(len(airs)), list(airs))
    ax.set_ylabel("tracking error (m)")
    ax.set_title(f"Truth vs the navigator's setpoint: RMS (bars), max (dashes), {len(seeds)} seeds")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    out.append(_save(fig, "realism_tracking.png"))
    return out


def _save(fig: object, name: str) -> Path:
    path = IMG / name
    fig.tight_layout()  # type: ignore[attr-defined]
    fig.savefig(path, dpi=110)  # type: ignore[attr-defined]
    import matplotlib.pyplot as plt

    plt.close(fig)  # type: ignore[arg-type]
    return path


# ----------------------------------------------------------------- cost
COST_CONFIGS = {  # name -> (SIM_WIND_SPD, SIM_WIND_TURB, estimation); wind from 270 deg
    "nothing": (0.0, 0.0, False), "steady wind 5 m/s": (5.0, 0.0, False), "Dryden 1.5 m/s": (0.0, 1.5, False),
    "noise + estimator": (0.0, 0.0, True), "all on": (5.0, 1.5, True),
}
COST_S = 60.0


def cost_flight(model: str, spd: float, turb: float, estimation: bool) -> float:
    """CPU seconds (this process) of COST_S simulated seconds: take-off to 5 m, a 20 m square, hold."""
    ap = make(model, (spd, 270.0, turb), estimation, 0)
    square = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0)]
    legs = [MissionItem(seq=i + 1, nav=Nav.WAYPOINT, target_ned=(n, e, -5.0)) for i, (n, e) in enumerate(square)]
    ap.set_mission([MissionItem(seq=0, nav=Nav.TAKEOFF, target_ned=(0.0, 0.0, -5.0)), *legs])
    assert ap.arm().ok and ap.start_mission().ok
    n = round(COST_S / ap.tick_s)
    t0 = time.process_time()
    for _ in range(n):
        ap.tick()
    cpu = time.process_time() - t0
    assert ap.crashed is None and ap.in_air, "the cost flight must stay in the air"
    return cpu


def cost(rounds: int) -> str:
    for model in MODELS.values():  # compile and warm every path once
        for spd, turb, est in COST_CONFIGS.values():
            make(model, (spd, 270.0, turb), est, 0).tick()
    lines = ["| model | configuration | sim s per CPU s (median) | CPU at 1x (%) | its cost over nothing, "
             "µs per sim s (median) |", "|---|---|---|---|---|"]
    for m, model in MODELS.items():
        cpus: dict[str, list[float]] = {name: [] for name in COST_CONFIGS}
        extra: dict[str, list[float]] = {name: [] for name in COST_CONFIGS}
        for r in range(rounds):
            got = {name: cost_flight(model, *cfg) for name, cfg in COST_CONFIGS.items()}
            for name, cpu in got.items():
                cpus[name].append(cpu)
                extra[name].append((cpu - got["nothing"]) / COST_S * 1e6)
            print(f"cost {m} round {r + 1}/{rounds}: " + ", ".join(f"{k} {COST_S / v:.0f}x" for k, v in got.items()),
                  flush=True)
        for name in COST_CONFIGS:
            cpu = statistics.median(cpus[name])
            part = "–" if name == "nothing" else f"{statistics.median(extra[name]):.0f}"
            lines.append(f"| {m} | {name} | {COST_S / cpu:.0f} | {100 * cpu / COST_S:.2f} | {part} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed (the plausibility study) / one round (--cost)")
    ap.add_argument("--cost", action="store_true", help="the cost figures instead of the plausibility study")
    ap.add_argument("--table", type=Path, default=ROOT / "benchmarks" / "realism_study.md",
                    help="where the Markdown table goes (--cost: its name with _cost)")
    args = ap.parse_args(argv)
    if args.cost:
        text = cost(1 if args.quick else 3)
    else:
        seeds = SEEDS[:1] if args.quick else SEEDS
        flights = study(seeds, AIRS)
        text = table(flights, seeds, AIRS)
        for path in figures(flights, seeds, AIRS):
            print(f"wrote {path.relative_to(ROOT)}")
    print(text)
    out = args.table.with_name(args.table.stem + "_cost.md") if args.cost else args.table
    out.write_text(text + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
