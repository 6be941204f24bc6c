"""Benchmark the compiled closed loop and the batched engine: real-time factor, vehicle-steps per second.

Run by hand, never in CI (timings on shared machines are noisy; quote the ratios measured in one run):

    python benchmarks/bench_batch.py            # quick: 2 s flights in the batch sweep (about 2 minutes)
    python benchmarks/bench_batch.py --full     # the paper's whole 20 s mission in the batch sweep too

Three parts, in one process so that the ratios share the machine's state:

1. one flight, the paper's 20 s mission at 1 kHz with the controller every step: ``closed_loop.fly``
   against ``simulate`` (the Python loop), Model 1 and Model 2, and the RK4 physics alone
   (``batch.advance_batch`` with the hover command held) as the floor;
2. the batched engine on N = 1 ... 10 000 Model 2 flights of the paper's mission (the toolbox cascade
   with Control Mixer 4, arm l1) from start points scattered by 0.5 m, on one core (serial runner)
   and on numba's threads (``--threads``, default 2);
3. the wall time that 10 000 whole paper missions would take at the measured rates.

Times are process CPU time (``time.process_time``) unless marked wall: on a loaded machine CPU time
is what one core delivers; wall time is what the user waits.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
from collections.abc import Callable

import numba
import numpy as np

from mavquad.batch import FlightConfig, advance_batch, config_from_run, pack, run
from mavquad.closed_loop import fly
from mavquad.experiment import PAPER_DURATION_S, RunSpec
from mavquad.simulate import simulate

ONE_FLIGHT = (
    ("Model 1 + paper PD", RunSpec(name="m1", model="simple", vehicle="paper_l1", controller="paper_pd")),
    ("Model 2 + paper PD", RunSpec(name="m2", model="full", vehicle="paper_l1", layout="plus", controller="paper_pd")),
    ("Model 2 + sl_quadrotor cascade (CM4)", RunSpec(name="m2c", model="full", vehicle="paper_l1", layout="plus",
                                                     controller="sl_quadrotor_cascade")),
)
NO_CONTACT = np.array([0.0, 2.0, 0.0, -1.0])  # models.kernels.advance: no ground, no tilt limit
MISSION = RunSpec(name="m2_paper", model="full", vehicle="paper_l1", layout="plus", controller="sl_quadrotor_cascade")


def timed(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Least CPU time and least wall time of ``repeat`` calls (the least disturbed)."""
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def one_flight(repeat: int) -> None:
    print(f"\n1. one flight: the paper's {PAPER_DURATION_S:.0f} s mission, RK4 at 1 kHz, controller every step "
          f"(best of {repeat}, CPU time)")
    print(f"   {'':38s} {'fly (compiled)':>16s} {'simulate':>10s} {'ratio':>6s} {'physics alone':>14s}")
    for label, spec in ONE_FLIGHT:
        c = config_from_run(spec)
        steps = round(c.duration_s / c.dt_s)

        def compiled(c: FlightConfig = c) -> object:
            return fly(c.model, c.controller, c.reference, c.x0, c.duration_s, dt_s=c.dt_s)

        def python_loop(c: FlightConfig = c) -> object:
            return simulate(c.model, c.controller, c.reference, c.x0, c.duration_s, dt_s=c.dt_s)

        log = fly(c.model, c.controller, c.reference, c.x0, c.duration_s, dt_s=c.dt_s, log_rate_hz=1 / c.dt_s)
        assert log.trajectory is not None
        states, commands = log.trajectory.x[:-1], log.trajectory.w[1:]

        def physics(c: FlightConfig = c, states: np.ndarray = states, commands: np.ndarray = commands) -> object:
            """The flight's own steps, each from its logged state with its command: the RK4 cost alone."""
            return advance_batch(c.model.kind, states, commands, c.model.plant, c.dt_s, 1, False, NO_CONTACT)

        compiled()
        physics()
        fast, _ = timed(compiled, repeat)
        slow, _ = timed(python_loop, max(1, repeat // 3))
        floor, _ = timed(physics, repeat)
        print(f"   {label:38s} {c.duration_s / fast:14.0f}x  {c.duration_s / slow:8.0f}x  {slow / fast:5.1f}"
              f"  {c.duration_s / floor:12.0f}x   ({steps / fast / 1e6:.2f} M steps/s; physics {floor / fast:.0%}"
              " of the step)")


def scattered_missions(count: int, duration_s: float, seed: int = 1) -> list[FlightConfig]:
    """The paper's Model 2 mission from start points scattered by N(0, 0.5 m) per axis."""
    base = config_from_run(MISSION, duration_s=duration_s)
    rng = np.random.default_rng(seed)
    configs = []
    for _ in range(count):
        x0 = base.x0.copy()
        x0[:3] += rng.normal(0.0, 0.5, 3)
        x0[2] = min(x0[2], -0.2)
        configs.append(dataclasses.replace(base, x0=x0))
    return configs


def batch_sweep(sizes: list[int], duration_s: float, threads: int) -> dict[tuple[int, int], float]:
    """Vehicle-steps per second of ``batch.run`` against N, serial and on ``threads`` threads."""
    print(f"\n2. batched engine: N Model 2 paper missions ({duration_s:g} s each, start scattered 0.5 m), "
          f"vehicle-steps per second")
    print(f"   {'N':>6s} {'1 core (CPU)':>14s} {'1 core (wall)':>14s} {f'{threads} threads (wall)':>18s} "
          f"{'speed-up':>9s}")
    run(pack(scattered_missions(2, 0.01)), parallel=False)  # load the compiled code
    numba.set_num_threads(threads)
    run(pack(scattered_missions(2 * threads, 0.01)), parallel=True)
    print(f"   (numba threading layer: {numba.threading_layer()})")
    rates: dict[tuple[int, int], float] = {}
    for n in sizes:
        batch = pack(scattered_missions(n, duration_s))
        repeat = max(1, min(5, 20_000 // (n * round(duration_s * 1000))))  # small batches: best of a few
        steps = float(np.sum(np.round(run(batch, parallel=False).summary["end_time_s"] / batch.dt)))
        cpu, wall = timed(lambda batch=batch: run(batch, parallel=False), repeat)
        _, wall_par = timed(lambda batch=batch: run(batch, parallel=True), repeat)
        rates[(n, 1)], rates[(n, threads)] = steps / cpu, steps / wall_par
        print(f"   {n:6d} {steps / cpu / 1e6:12.3f} M {steps / wall / 1e6:12.3f} M {steps / wall_par / 1e6:16.3f} M "
              f"{wall / wall_par:8.2f}x")
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="fly the whole 20 s mission in the batch sweep")
    ap.add_argument("--repeat", type=int, default=5, help="repeats of the one-flight timings")
    ap.add_argument("--threads", type=int, default=min(2, numba.config.NUMBA_NUM_THREADS))
    ap.add_argument("--sizes", default="1,10,100,1000,10000", help="batch sizes N, comma-separated")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}; Python {platform.python_version()}, numpy {np.__version__}, "
          f"numba {numba.__version__}")
    one_flight(args.repeat)
    sizes = [int(s) for s in args.sizes.split(",")]
    rates = batch_sweep(sizes, PAPER_DURATION_S if args.full else 2.0, args.threads)
    biggest = max(sizes)
    steps = 10_000 * PAPER_DURATION_S / 1e-3
    print(f"\n3. 10 000 whole paper missions (Model 2, {steps:.0e} vehicle-steps) at the N = {biggest} rates: "
          f"{steps / rates[(biggest, 1)]:.0f} s on one core, {steps / rates[(biggest, args.threads)]:.0f} s on "
          f"{args.threads} threads (wall, this machine's load)")
    print(f"   load average at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
