"""Write experiment results: one CSV per run, the paper-style PNG figures and a summary table.

Plots and tables use the mission's reading of the paper's coordinates: North, East, Up (m) and
the heading as a compass angle (deg), so the numbers match the paper's text.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavquad.control.reference import PAPER_WAYPOINTS_NEU
from mavquad.simulate import SimResult

__all__ = ["RunSummary", "summarize", "write_csv", "write_figures", "write_l2_isolation", "write_summary"]

_NEU = np.array([1.0, 1.0, -1.0])


@dataclass(frozen=True, slots=True)
class RunSummary:
    """The figures of merit of one run."""

    name: str
    outcome: str
    end_time_s: float
    rms_error_m: float
    max_error_m: float
    final_error_m: float
    final_heading_deg: float
    rms_rate_rad_s: float  # RMS body angular rate: how smooth the flight is


def summarize(name: str, r: SimResult) -> RunSummary:
    """Tracking error against the reference (3-D distance), outcome and final heading."""
    err = np.linalg.norm(r.x[:, :3] - r.ref_pos_ned, axis=1)
    goal = np.array(PAPER_WAYPOINTS_NEU[-1][0]) * _NEU
    rate = np.linalg.norm(r.x[:, 9:12], axis=1)
    return RunSummary(name, r.end.value, r.end_time_s, float(np.sqrt(np.mean(err**2))), float(err.max()),
                      float(np.linalg.norm(r.x[-1, :3] - goal)), math.degrees(r.x[-1, 5]),
                      float(np.sqrt(np.mean(rate**2))))


def write_csv(path: Path, r: SimResult) -> None:
    """Samples of one run: time, NEU position, Euler angles (deg), velocities, rates, rotors, reference."""
    cols = ["t_s", "north_m", "east_m", "up_m", "roll_deg", "pitch_deg", "heading_deg",
            "vn_m_s", "ve_m_s", "vd_m_s", "p_rad_s", "q_rad_s", "r_rad_s",
            "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s",
            "ref_north_m", "ref_east_m", "ref_up_m", "ref_heading_deg"]
    pos = r.x[:, :3] * _NEU
    ref = r.ref_pos_ned * _NEU
    data = np.column_stack([r.t, pos, np.degrees(r.x[:, 3:6]), r.x[:, 6:12], r.w, ref, np.degrees(r.ref_yaw)])
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerows([f"{v:.6g}" for v in row] for row in data)


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_3d(path: Path, runs: Sequence[tuple[str, SimResult]], title: str) -> None:
    """3-D path of each run beside the reference and the waypoints (paper Fig. 5)."""
    plt = _figure()
    fig = plt.figure(figsize=(6 * len(runs), 5.5))
    for i, (label, r) in enumerate(runs):
        ax = fig.add_subplot(1, len(runs), i + 1, projection="3d")
        pos, ref = r.x[:, :3] * _NEU, r.ref_pos_ned * _NEU
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="reference")
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], lw=1.8, label=label)
        wp = np.array([w[0] for w in PAPER_WAYPOINTS_NEU])
        ax.scatter(wp[:, 0], wp[:, 1], wp[:, 2], c="r", s=30, label="waypoints")
        if not r.completed:
            ax.scatter(*pos[-1], marker="x", c="k", s=80, label=f"{r.end.value} at {r.end_time_s:.2f} s")
        ax.set_xlabel("North x (m)")
        ax.set_ylabel("East y (m)")
        ax.set_zlabel("Up z (m)")
        ax.set_title(label)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_states(path: Path, runs: Sequence[tuple[str, SimResult]], title: str) -> None:
    """x, y, z and heading against time with the reference (paper Figs. 6-8)."""
    plt = _figure()
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    names = ["North x (m)", "East y (m)", "Up z (m)", "heading ψ (deg)"]
    ref_run = runs[0][1]
    refs = [*list((ref_run.ref_pos_ned * _NEU).T), np.degrees(ref_run.ref_yaw)]
    for k, ax in enumerate(axes):
        ax.plot(ref_run.t, refs[k], "k--", lw=1, label="reference")
        for label, r in runs:
            vals = (r.x[:, k] * _NEU[k]) if k < 3 else np.degrees(r.x[:, 5])
            line, = ax.plot(r.t, vals, lw=1.5, label=label)
            if not r.completed:
                ax.axvline(r.end_time_s, color=line.get_color(), ls=":", lw=1)
        ax.set_ylabel(names[k])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(out: Path, results: dict[str, SimResult]) -> list[Path]:
    """The paper's Figs. 5-8 from runs named model{1,2}_{l1,l2}."""
    r = results
    figs = [
        ("fig5_trajectories_l1.png", plot_3d, [("Model 1", r["model1_l1"]), ("Model 2", r["model2_l1"])],
         "Fig. 5: 3-D trajectories, arm l1 = 0.315 m"),
        ("fig6_states_l1.png", plot_states, [("Model 1", r["model1_l1"]), ("Model 2", r["model2_l1"])],
         "Fig. 6: x, y, z, ψ of both models, arm l1 = 0.315 m"),
        ("fig7_model1_arms.png", plot_states, [("Model 1, l1", r["model1_l1"]), ("Model 1, l2", r["model1_l2"])],
         "Fig. 7: Model 1 with arm l1 = 0.315 m and l2 = 1 m"),
        ("fig8_model2_arms.png", plot_states, [("Model 2, l1", r["model2_l1"]), ("Model 2, l2", r["model2_l2"])],
         "Fig. 8: Model 2 with arm l1 = 0.315 m and l2 = 1 m"),
    ]
    paths = []
    for fname, fn, runs, title in figs:
        fn(out / fname, runs, title)
        paths.append(out / fname)
    return paths


def write_l2_isolation(out: Path, results: dict[str, SimResult]) -> Path:
    """Model 2 in sl_quadrotor with l2: what makes it fail (altitude and rotor speeds against time)."""
    plt = _figure()
    runs = [("l2, 1 ms step, Control Mixer 4 (paper setup)", results["model2_l2"]),
            ("l2, 0.2 ms step, Control Mixer 4", results["m2_sl_cm4_dt0.2ms_l2"]),
            ("l2, 1 ms step, exact mixer", results["m2_sl_exact_l2"]),
            ("l1, 1 ms step, Control Mixer 4", results["model2_l1"])]
    fig, (ax_up, ax_w) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ref = results["model2_l2"]
    ax_up.plot(ref.t, -ref.ref_pos_ned[:, 2], "k--", lw=1, label="reference")
    for label, r in runs:
        ax_up.plot(r.t, -r.x[:, 2], lw=1.4, label=label)
        ax_w.plot(r.t, np.abs(r.w[:, 0]), lw=0.8, label=label)
    ax_up.set_ylabel("Up z (m)")
    ax_w.set_ylabel("rotor N speed |ω| (rad/s)")
    ax_w.set_xlabel("time (s)")
    ax_w.set_ylim(0, 2500)
    ax_up.legend(fontsize=8)
    for ax in (ax_up, ax_w):
        ax.grid(alpha=0.3)
    fig.suptitle("Model 2 with the toolbox's sl_quadrotor controller: why arm l2 = 1 m fails")
    fig.tight_layout()
    path = out / "fig9_l2_isolation.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_summary(path: Path, summaries: Sequence[RunSummary]) -> str:
    """A Markdown table of the runs; written to ``path`` and returned."""
    lines = ["| run | outcome | end (s) | RMS error (m) | max error (m) | final distance to (0,0,0) (m) "
             "| final heading (deg) | RMS body rate (rad/s) |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {s.name} | {s.outcome} | {s.end_time_s:.2f} | {s.rms_error_m:.3f} | {s.max_error_m:.3f} | "
              f"{s.final_error_m:.3f} | {s.final_heading_deg:.1f} | {s.rms_rate_rad_s:.3f} |" for s in summaries]
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text
