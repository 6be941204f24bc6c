"""RotorPy's batched engine and mavquad's batched engine in one run: vehicle-steps per second on one core.

Run by hand with the Python of a separate venv that has rotorpy and a CPU torch (never the project's
venv, never a project dependency); the mavquad half runs in a subprocess of the project's venv:

    python3 -m venv /tmp/rotorpy-venv && /tmp/rotorpy-venv/bin/pip install rotorpy torch torchdiffeq roma
    /tmp/rotorpy-venv/bin/python benchmarks/bench_rotorpy.py            # N = 1, 10, 100, 1000; 20 s flights

- **RotorPy 3.0**: ``BatchedMultirotor`` (PyTorch, double precision, ``integrator="rk4"`` through
  torchdiffeq, aerodynamic drag on, motor lag as the vehicle file has it) flown by
  ``BatchedSE3Control`` (``cmd_motor_speeds``) at RotorPy's usual 100 Hz step (t_step = 0.01 s,
  the controller every step) holding ``BatchedHoverTraj`` from start points scattered by +-0.5 m:
  the loop of ``simulate_batch`` (trajectory, controller, vehicle step) without its per-step logging,
  IMU and collision checks. Vehicle: RotorPy's default ``hummingbird_params``.
- **mavquad**: ``mavquad.batch.run(..., parallel=False)`` on the paper's Model 2 mission (toolbox
  cascade, Control Mixer 4, arm l1, 20 s at 1 kHz, start points scattered by 0.5 m), the flights of
  ``benchmarks/bench_batch.py``.

Both on one thread: ``torch.set_num_threads(1)`` here, ``NUMBA_NUM_THREADS=1`` for the subprocess.
Times are process CPU time (the least of three runs for N <= 10).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SIZES = (1, 10, 100, 1000)


def mavquad_rates(sizes: list[int], duration_s: float) -> dict[int, float]:
    """Vehicle-steps per CPU second of mavquad's serial batched runner (run inside the project venv)."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_batch import scattered_missions

    from mavquad.batch import pack, run

    run(pack(scattered_missions(2, 0.01)), parallel=False)  # compile / load the cached code
    rates = {}
    for n in sizes:
        batch = pack(scattered_missions(n, duration_s))
        best = float("inf")
        for _ in range(3 if n <= 10 else 1):
            c0 = time.process_time()
            result = run(batch, parallel=False)
            best = min(best, time.process_time() - c0)
        rates[n] = float(np.sum(np.round(result.summary["end_time_s"] / batch.dt))) / best
    return rates


def rotorpy_rates(sizes: list[int], duration_s: float, dt_s: float) -> dict[int, float]:
    """Vehicle-steps per CPU second of RotorPy's batched vehicle + controller + trajectory loop."""
    import numpy as np
    import torch
    from rotorpy.controllers.quadrotor_control import BatchedSE3Control
    from rotorpy.trajectories.hover_traj import BatchedHoverTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams

    torch.set_num_threads(1)
    device = torch.device("cpu")
    hover_w = float(np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"])))
    steps = round(duration_s / dt_s)
    rates = {}
    for n in sizes:
        rng = np.random.default_rng(1)
        params = BatchedMultirotorParams([quad_params] * n, n, device)
        start = torch.tensor(rng.uniform(-0.5, 0.5, (n, 3)), dtype=torch.double)
        state0 = {"x": start.clone(), "v": torch.zeros(n, 3, dtype=torch.double),
                  "q": torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.double).repeat(n, 1),
                  "w": torch.zeros(n, 3, dtype=torch.double), "wind": torch.zeros(n, 3, dtype=torch.double),
                  "rotor_speeds": torch.full((n, 4), hover_w, dtype=torch.double)}
        vehicle = BatchedMultirotor(params, n, state0, device, control_abstraction="cmd_motor_speeds",
                                    integrator="rk4")
        controller = BatchedSE3Control(params, n, device)
        trajectory = BatchedHoverTraj(n, x0=np.zeros((n, 3)))
        best = float("inf")
        for _ in range(3 if n <= 10 else 1):
            state = {k: v.clone() for k, v in state0.items()}
            c0 = time.process_time()
            with torch.no_grad():
                for i in range(steps):
                    t = i * dt_s
                    control = controller.update(t, state, trajectory.update(t))
                    state = vehicle.step(state, control, dt_s)
            best = min(best, time.process_time() - c0)
        err, err0 = (float(torch.linalg.norm(x, dim=-1).max()) for x in (state["x"], start))
        assert duration_s < 5 or err < err0 / 2, f"RotorPy hover did not converge: {err0:.3g} m -> {err:.3g} m"
        rates[n] = n * steps / best
    return rates


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="N values, comma-separated")
    parser.add_argument("--duration", type=float, default=20.0, help="flight length, s")
    parser.add_argument("--rotorpy-dt", type=float, default=0.01, help="RotorPy's step, s (its usual 100 Hz)")
    parser.add_argument("--project-python", default=str(ROOT / ".venv" / "bin" / "python"),
                        help="the project venv's python, for the mavquad half")
    parser.add_argument("--mavquad-only", action="store_true", help=argparse.SUPPRESS)  # the subprocess's role
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.mavquad_only:
        print(json.dumps(mavquad_rates(sizes, args.duration)))
        return 0
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.run([args.project_python, __file__, "--mavquad-only", "--sizes", args.sizes,
                           "--duration", str(args.duration)], capture_output=True, text=True, env=env, check=True,
                          cwd=ROOT, timeout=1800)
    mavquad = {int(k): v for k, v in json.loads(proc.stdout.splitlines()[-1]).items()}
    import rotorpy
    import torch

    rotorpy_ = rotorpy_rates(sizes, args.duration, args.rotorpy_dt)
    print(f"one core: torch {torch.__version__} threads {torch.get_num_threads()}, rotorpy "
          f"{getattr(rotorpy, '__version__', '3.0.0')}, NUMBA_NUM_THREADS=1; {args.duration:g} s flights, "
          "vehicle-steps per CPU second\n")
    print(f"| N | RotorPy batched ({args.rotorpy_dt * 1e3:g} ms step, SE3, hover) | "
          "mavquad batch (1 ms step, Model 2 + cascade, paper mission) | mavquad / RotorPy |")
    print("|---:|---:|---:|---:|")
    for n in sizes:
        print(f"| {n} | {rotorpy_[n]:,.0f} | {mavquad[n]:,.0f} | {mavquad[n] / rotorpy_[n]:.0f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
