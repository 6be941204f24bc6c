"""Rotor layouts as data: hub positions (body FRD) and spin directions, and the allocation matrix.

Rotor speeds are signed, as in the Robotics Toolbox: a positive speed spins the rotor
counter-clockwise seen from above, so its reaction torque on the body is +k w|w| about z (FRD).

====== ========================================= ==============================
layout rotors (index 0..3)                         spin signs
====== ========================================= ==============================
x      paper Fig. 1 / eq. 3: 1 front-right,         -, +, -, +  (1, 3 clockwise)
       2 front-left, 3 rear-left, 4 rear-right
plus   toolbox: N (front), E (right), S, W          +, -, +, -
====== ========================================= ==============================
"""

from __future__ import annotations

import math

import numpy as np

from mavquad.params import FrameParams
from mavquad.state import FloatArray

__all__ = ["LAYOUTS", "allocation_matrix", "rotor_positions", "rotor_spins"]

# azimuth of each hub from body +x towards +y (deg), and spin sign
LAYOUTS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "x": ((45.0, -45.0, -135.0, 135.0), (-1.0, 1.0, -1.0, 1.0)),
    "plus": ((0.0, 90.0, 180.0, 270.0), (1.0, -1.0, 1.0, -1.0)),
}


def rotor_positions(frame: FrameParams) -> FloatArray:
    """Hub positions, shape (4, 3), body FRD, m."""
    azimuths, _ = LAYOUTS[frame.layout]
    if frame.layout == "plus":  # the toolbox's own i / n * 2 pi, so that positions match it bit for bit
        angles = [i / 4 * 2 * math.pi for i in range(4)]
    else:
        angles = [math.radians(az) for az in azimuths]
    d, h = frame.arm_length_m, frame.rotor_height_m
    return np.array([[d * math.cos(a), d * math.sin(a), h] for a in angles])


def rotor_spins(frame: FrameParams) -> FloatArray:
    """Spin sign of each rotor (+1 counter-clockwise seen from above)."""
    return np.array(LAYOUTS[frame.layout][1])


def allocation_matrix(positions: FloatArray, spins: FloatArray, b: float, k: float) -> FloatArray:
    """A with [Mx, My, Mz, T]^T = A w^2 for thrust along -z_body (no flapping).

    Mx = -sum y_i b w_i^2, My = sum x_i b w_i^2, Mz = sum s_i k w_i^2, T = sum b w_i^2 (upward).
    """
    return np.array([
        -positions[:, 1] * b,
        positions[:, 0] * b,
        spins * k,
        np.full(len(spins), b),
    ])
