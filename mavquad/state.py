"""The one state-vector layout and frame convention that every model, controller and the vehicle share.

State ``x`` is a flat float64 array of 12:

=======  =========  ==========================================================
index    name       meaning
=======  =========  ==========================================================
0..2     pos_ned    position of the CoG in the world frame, m: x North, y East, z Down
3..5     euler      roll phi, pitch theta, yaw psi, rad (ZYX: R = Rz(psi) Ry(theta) Rx(phi))
6..8     vel_ned    velocity of the CoG in the world frame, m/s
9..11    rate_frd   body angular rate p, q, r, rad/s, body frame x Forward, y Right, z Down
=======  =========  ==========================================================

R maps body FRD vectors into the world NED frame. This is MAVLink's convention and the Robotics
Toolbox's (whose own layout is [pos, yaw, pitch, roll, vel, pqr]; see ``to_rtb`` / ``from_rtb``).

The paper writes Model 1 in a z-up world frame. Its frame is this one turned by 180 deg about
x (x North, y West, z Up; body x Forward, y Left, z Up), a proper rotation, so:
(x, y, z)_up = (x, -y, -z)_ned, (phi, theta, psi)_up = (phi, -theta, -psi)_ned,
(p, q, r)_up = (p, -q, -r)_frd. ``to_paper_frame`` applies it; it is the only place it is written.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "EULER",
    "N_STATES",
    "POS",
    "RATE",
    "VEL",
    "FloatArray",
    "from_rtb",
    "hover_state",
    "to_paper_frame",
    "to_rtb",
]

N_STATES = 12
POS = slice(0, 3)
EULER = slice(3, 6)
VEL = slice(6, 9)
RATE = slice(9, 12)

_RTB_ORDER = np.array([0, 1, 2, 5, 4, 3, 6, 7, 8, 9, 10, 11])
# (x, y, z, phi, theta, psi, vx, vy, vz, p, q, r) in NED -> the paper's z-up frame
_PAPER_SIGNS = np.array([1.0, -1, -1, 1, -1, -1, 1, -1, -1, 1, -1, -1])


def hover_state(pos_ned: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> FloatArray:
    """A state at rest, level, at ``pos_ned`` with heading ``yaw_rad``."""
    x = np.zeros(N_STATES)
    x[POS] = pos_ned
    x[5] = yaw_rad
    return x


def to_rtb(x: FloatArray) -> FloatArray:
    """This layout -> the Robotics Toolbox's [x y z yaw pitch roll vx vy vz p q r]."""
    return np.asarray(x, dtype=float)[_RTB_ORDER]


def from_rtb(x_rtb: FloatArray) -> FloatArray:
    """The Robotics Toolbox's layout -> this one (the permutation is its own inverse)."""
    return np.asarray(x_rtb, dtype=float)[_RTB_ORDER]


def to_paper_frame(x: FloatArray) -> FloatArray:
    """NED/FRD state -> the paper's z-up frame (its own inverse). Rates stay body rates."""
    return np.asarray(x, dtype=float) * _PAPER_SIGNS
