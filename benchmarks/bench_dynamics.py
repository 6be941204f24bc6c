"""Benchmark the numerical core: derivative cost, closed-loop steps per second, real-time factor.

Run by hand, never in CI (timings on shared machines are noisy; quote the ratios):

    python benchmarks/bench_dynamics.py [--repeat 5]

With the optional ``rtb`` extra installed (``pip install -e '.[rtb]'``) it also integrates the
Robotics Toolbox's own ``MultiRotor.deriv`` with the same RK4, step and hover input in the same
run, as the baseline; the figures go to docs/performance.md by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time

import numpy as np

from mavquad.experiment import PAPER_DURATION_S, RunSpec, run
from mavquad.models import build_model
from mavquad.params import load_vehicle
from mavquad.state import hover_state, to_rtb


def best_of(repeat: int, fn) -> float:
    """Smallest wall time of ``repeat`` calls (the least disturbed)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def derivative_rate(name: str, n: int = 200_000) -> float:
    model = build_model(name, load_vehicle("rtb_quadrotor"))
    x, w = hover_state((0, 0, -5)), model.hover_speeds()
    model.derivative(x, w)
    t0 = time.perf_counter()
    for _ in range(n):
        model.derivative(x, w)
    return n / (time.perf_counter() - t0)


def rtb_baseline(steps: int) -> float | None:
    """Steps/s of RTB-python's MultiRotor.deriv in a plain-Python RK4 at hover (None if not installed)."""
    try:
        from roboticstoolbox.blocks.quad_model import quadrotor
        from roboticstoolbox.blocks.uav import MultiRotor
    except ImportError:
        return None
    block = MultiRotor(quadrotor, groundcheck=False)
    v = load_vehicle("rtb_quadrotor")
    w = np.array([1, -1, 1, -1.0]) * v.hover_rotor_speed_rad_s()
    x = to_rtb(hover_state((0, 0, -5)))
    dt = 1e-3

    def f(s: np.ndarray) -> np.ndarray:
        return np.asarray(block.deriv(0.0, [w], s))

    t0 = time.perf_counter()
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return steps / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    for name in ("simple", "full"):
        print(f"derivative, {name:6s}: {derivative_rate(name) / 1e6:.2f} M evaluations/s (Python call included)")
    rows = []
    for label, spec in (("Model 1 + paper PD", RunSpec(name="m1", model="simple", vehicle="paper_l1",
                                                      controller="paper_pd")),
                        ("Model 2 + paper PD", RunSpec(name="m2", model="full", vehicle="paper_l1", layout="plus",
                                                      controller="paper_pd")),
                        ("Model 2 + RVC3 cascade", RunSpec(name="m2c", model="full", vehicle="paper_l1",
                                                           layout="plus", controller="rvc3_cascade"))):
        run(spec)  # compile and warm up
        wall = best_of(args.repeat, lambda spec=spec: run(spec))
        steps = PAPER_DURATION_S / spec.dt_s
        rows.append((label, steps / wall, PAPER_DURATION_S / wall))
    baseline_steps = 20_000
    rtb = rtb_baseline(baseline_steps)
    print("\nclosed loop, controller every step, RK4 at 1 kHz, the paper's 20 s flight (best of "
          f"{args.repeat}):")
    for label, sps, rtf in rows:
        ratio = f", {sps / rtb:5.0f}x the toolbox baseline" if rtb else ""
        print(f"  {label:24s} {sps:10.0f} steps/s   real-time factor {rtf:6.1f}x{ratio}")
    if rtb:
        print(f"  {'RTB MultiRotor (no ctrl)':24s} {rtb:10.0f} steps/s   real-time factor {rtb * 1e-3:6.2f}x")
    else:
        print("  (toolbox baseline skipped: pip install -e '.[rtb]')")
    # how the cost splits: physics alone vs the whole loop
    model = build_model("full", dataclasses.replace(load_vehicle("paper_l1")))
    x, w = hover_state((0, 0, -5)), model.hover_speeds()
    t_phys = statistics.median(best_of(1, lambda: [model.step(x, w, 1e-3) for _ in range(20_000)]) for _ in range(3))
    print(f"\nModel 2 RK4 step alone (one call per step): {20_000 / t_phys:.0f} steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
