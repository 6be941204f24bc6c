"""Mixers: a wrench demand (thrust, body moments) to signed rotor speeds, with speed limits.

Every mixer inverts an *assumed* allocation matrix (``mavquad.frames.allocation_matrix``), then
clips w^2 per rotor to [w_min^2, w_max^2] and applies the frame's spin signs. The presets
differ only in what they assume:

============  ==========================================================================
exact         the true hub positions and k: delivers the demand exactly (RTB-python's
              MultiRotorMixer for the plus frame, which it equals to rounding)
paper_eq3     the paper's eq. 3 as printed: unit lever arm (no l), true k/b; so the arm
              length scales the attitude loop gain (erratum 8)
matlab_cm4    sl_quadrotor's "Control Mixer 4": per-rotor thrust differences, i.e. lever
              arm 1/2 m and k/b = 1/4 m assumed; ignores d (model2.md 4.1)
============  ==========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavquad.control.kernels import mix
from mavquad.frames import allocation_matrix, rotor_positions, rotor_spins
from mavquad.params import MIXERS, VehicleParams
from mavquad.state import FloatArray

__all__ = ["Mixer", "build_mixer"]


@dataclass(frozen=True, slots=True)
class Mixer:
    """Demand -> rotor speeds through a precomputed inverse allocation."""

    preset: str
    inverse: FloatArray  # (4, 4): [Mx, My, Mz, T] -> w^2
    spins: FloatArray
    w2_min: float
    w2_max: float

    def __call__(self, moment_frd: FloatArray, thrust_n: float) -> FloatArray:
        """Signed rotor speeds (rad/s) for body moments (N m, FRD) and upward thrust (N)."""
        return mix(self.inverse, self.spins, self.w2_min, self.w2_max,
                   float(moment_frd[0]), float(moment_frd[1]), float(moment_frd[2]), float(thrust_n))


def build_mixer(preset: str, vehicle: VehicleParams, w_min: float, w_max: float) -> Mixer:
    """Mixer ``preset`` for ``vehicle``'s frame, limited to ``w_min``..``w_max`` rad/s."""
    if preset not in MIXERS:
        raise ValueError(f"unknown mixer {preset!r}; choose one of {MIXERS}")
    pos = rotor_positions(vehicle.frame)
    spins = rotor_spins(vehicle.frame)
    b, k = vehicle.rotor.thrust_factor, vehicle.rotor.torque_factor
    lever = float(np.max(np.abs(pos[:, 0])))  # per-axis moment arm: l/sqrt(2) for x, d for plus
    if preset == "paper_eq3":
        pos, k_assumed = pos / lever, k
    elif preset == "matlab_cm4":
        pos, k_assumed = pos / (2 * lever), b / 4
    else:
        k_assumed = k
    inverse = np.asarray(np.linalg.inv(allocation_matrix(pos, spins, b, k_assumed)), dtype=np.float64)
    return Mixer(preset, inverse, spins, w_min**2, w_max**2)
