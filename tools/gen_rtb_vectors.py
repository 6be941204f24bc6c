"""Generate the Robotics Toolbox test vectors in tests/data/rtb_vectors.json.

Needs the optional extra ``rtb`` (``pip install -e .[rtb]``: roboticstoolbox-python, bdsim).
Rerunnable: a fixed seed gives the same file. CI only reads the JSON, so it needs no toolbox.

    python tools/gen_rtb_vectors.py [--out tests/data/rtb_vectors.json] [--n 200]

For each parameter set it draws random states (toolbox layout [x y z yaw pitch roll v pqr]) and
random signed rotor speeds, and records ``MultiRotor.deriv``; and random wrench demands through
``MultiRotorMixer.output``.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

# (name, overrides of the toolbox's quad_model dict); the test applies the same to rtb_quadrotor.toml
PARAMETER_SETS = {
    "mdl_quadrotor": {},
    "paper_l1": {"J": [0.05, 0.05, 0.10]},
    "paper_l2": {"J": [0.05, 0.05, 0.10], "d": 1.0},
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "tests/data/rtb_vectors.json")
    ap.add_argument("--n", type=int, default=200, help="vectors per parameter set")
    ap.add_argument("--seed", type=int, default=20261213)
    args = ap.parse_args()
    try:
        import roboticstoolbox
        from roboticstoolbox.blocks.quad_model import quadrotor
        from roboticstoolbox.blocks.uav import MultiRotor, MultiRotorMixer
    except ImportError as exc:
        print(f"gen_rtb_vectors: needs the 'rtb' extra ({exc})", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    out: dict[str, object] = {"toolbox_version": roboticstoolbox.__version__, "sets": {}}
    for name, overrides in PARAMETER_SETS.items():
        model = copy.deepcopy(quadrotor)
        if "J" in overrides:
            model["J"] = np.diag(overrides["J"])
        if "d" in overrides:
            model["d"] = overrides["d"]
        block = MultiRotor(model, groundcheck=False, speedcheck=True)
        derivs = []
        for _ in range(args.n):
            x = np.r_[rng.uniform(-10, 10, 2), rng.uniform(-10, -0.5),  # z < 0: above ground
                      rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2),
                      rng.uniform(-6, 6, 3), rng.uniform(-4, 4, 3)]
            w = rng.uniform(200, 1400, 4) * rng.choice([-1.0, 1.0], 4)
            dx = block.deriv(0.0, [w], x.copy())
            derivs.append({"x": x.tolist(), "w": w.tolist(), "dx": np.asarray(dx).tolist()})
        mixes = []
        for wmin, wmax in ((5.0, 1000.0), (5.0, 1500.0)):
            mixer = MultiRotorMixer(model, wmax=wmax, wmin=wmin)
            for _ in range(args.n // 4):
                tau = np.r_[rng.uniform(-3, 3, 2), rng.uniform(-0.3, 0.3), rng.uniform(-80, -5)]
                w = mixer.output(0.0, list(tau), None)[0]
                mixes.append({"wmin": wmin, "wmax": wmax, "tau": tau.tolist(), "w": np.asarray(w).tolist()})
        out["sets"][name] = {"overrides": overrides, "deriv": derivs, "mixer": mixes}  # type: ignore[index]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=0))
    print(f"wrote {args.out} ({len(PARAMETER_SETS)} sets x {args.n} derivatives)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
