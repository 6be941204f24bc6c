"""The vehicle's compiled inner loop: controller samples and physics for N vehicles in one call.

The autopilot (``mavquad.autopilot``) is split as PX4 splits it: the outer loop (navigation,
mode logic, landing detection; Python) runs once per navigation period and leaves each vehicle a
control row; this module then runs, for every vehicle, ``ticks`` controller samples, each holding
its rotor command for ``every`` RK4 steps (``models.kernels.advance``: ground contact and crash
checks). Between navigation periods a position setpoint moves on along its own velocity and
acceleration (a trajectory setpoint, as PX4's position controller consumes one), so the
controller tracks the navigator's path, not a staircase of it.

A vehicle's row (:class:`ControlRows`, one row per vehicle):

=========  =================================================================================
law        LAW_PAPER_PD or LAW_CASCADE: which compiled law ``k`` belongs to
mode       the setpoint kind (``control.kernels.SP_*``) of ``sp``
command    CMD_CONTROL (the law flies) or CMD_FIXED (rotors held at ``w_fixed``: disarmed, idle)
sp         the setpoint vector (``control.kernels`` layouts), 11 slots
k          the law's constant vector (gains, vehicle constants, mixer), zero-padded to K_SLOTS
w_fixed    signed rotor speeds (rad/s) for CMD_FIXED
mask       per-rotor factor applied to the law's output (an injected motor failure: 0)
kind       the model (``models.kernels.MODEL_*``) and ``plant`` its plant vector
contact    ground and crash limits (``models.kernels.C_*``); ``on_ground`` its contact flag
estimate   1: the law sees the truth plus ``error`` (estimate - truth at the period's start), as a
           vehicle flying on its estimator; 0: the truth (exact sensors)
=========  =================================================================================
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mavquad.control import kernels as ck
from mavquad.control.controllers import SETPOINT_SLOTS
from mavquad.models import kernels as mk
from mavquad.state import N_STATES

__all__ = ["CMD_CONTROL", "CMD_FIXED", "K_SLOTS", "LAW_CASCADE", "LAW_PAPER_PD", "SP_SLOTS", "ControlRows", "step"]

LAW_PAPER_PD, LAW_CASCADE = range(2)
CMD_CONTROL, CMD_FIXED = range(2)
SP_SLOTS = SETPOINT_SLOTS
K_SLOTS = 40  # room for either law's constant vector


# float-row slots: state, setpoint, law constants, fixed rotors, motor mask, contact, rotors out; then the plant
X0, SP0 = 0, N_STATES
K0 = SP0 + SP_SLOTS
WF0 = K0 + K_SLOTS
MASK0 = WF0 + 4
CONTACT0 = MASK0 + 4
W0 = CONTACT0 + 4
E0 = W0 + 4
PLANT0 = E0 + N_STATES
# int-row slots
I_LAW, I_MODE, I_COMMAND, I_KIND, I_GROUND, I_ACTIVE, I_TAKEN, I_STATUS, I_ESTIMATE = range(9)


class ControlRows:
    """The inputs and outputs of :func:`step` for ``n`` vehicles, one row each (layout in the module doc).

    Everything lives in one float and one int matrix (one compiled call unboxes two arrays, not
    twenty); the named attributes are views of their columns.
    """

    def __init__(self, n: int) -> None:
        self.f = np.zeros((n, PLANT0 + mk.N_PLANT))
        self.i = np.zeros((n, 9), dtype=np.int64)
        self.i[:, I_COMMAND] = CMD_FIXED
        self.i[:, I_ACTIVE] = 1
        self.x = self.f[:, X0:SP0]
        self.sp = self.f[:, SP0:K0]
        self.k = self.f[:, K0:WF0]
        self.w_fixed = self.f[:, WF0:MASK0]
        self.mask = self.f[:, MASK0:CONTACT0]
        self.mask[:] = 1.0
        self.contact = self.f[:, CONTACT0:W0]
        self.w = self.f[:, W0:E0]  # out: the rotor speeds of the last sample
        self.error = self.f[:, E0:PLANT0]  # estimate - truth, held over the period (used when ``estimate``)
        self.plant = self.f[:, PLANT0:]
        (self.law, self.mode, self.command, self.kind, self.on_ground, self.active, self.taken, self.status,
         self.estimate) = (self.i[:, c] for c in range(9))


@njit(cache=True)
def _extrapolate(sp: np.ndarray, t: float) -> None:
    """Move a position setpoint ``t`` s along its velocity and acceleration (finite entries only)."""
    for a in range(3):
        p, v, acc = sp[a], sp[3 + a], sp[8 + a]
        if math.isfinite(v) and math.isfinite(acc):
            if math.isfinite(p):
                sp[a] = p + v * t + 0.5 * acc * t * t
            sp[3 + a] = v + acc * t
    if math.isfinite(sp[6]) and math.isfinite(sp[7]):
        sp[6] = sp[6] + sp[7] * t


@njit(cache=True)
def _step_all(f: np.ndarray, ints: np.ndarray, plant0: int, dt: float, every: int, ticks: int) -> None:
    for i in range(f.shape[0]):
        row = f[i]
        ir = ints[i]
        ir[I_TAKEN] = 0
        ir[I_STATUS] = mk.STATUS_OK
        if ir[I_ACTIVE] == 0:
            continue
        x = row[X0:SP0].copy()
        sp = row[SP0:K0].copy()
        k = row[K0:WF0]
        plant = row[plant0:]
        contact = row[CONTACT0:W0]
        ground = ir[I_GROUND] != 0
        w = row[WF0:MASK0].copy()
        for _ in range(ticks):
            if ir[I_COMMAND] == CMD_CONTROL:
                xc = x
                if ir[I_ESTIMATE] != 0:  # the law flies on the estimate: the truth plus the period's error
                    xc = x + row[E0:PLANT0]
                if ir[I_LAW] == LAW_PAPER_PD:
                    w = ck.paper_pd_rotors(xc, ir[I_MODE], sp, k)
                else:
                    w = ck.cascade_rotors(xc, ir[I_MODE], sp, k)
                for r in range(4):
                    w[r] *= row[MASK0 + r]
            x, n, st, ground = mk.advance(ir[I_KIND], x, w, plant, dt, every, ground, contact)
            ir[I_TAKEN] += n
            if st != mk.STATUS_OK:
                ir[I_STATUS] = st
                break
            if ir[I_MODE] == ck.SP_POSITION:
                _extrapolate(sp, dt * every)
        row[X0:SP0] = x
        row[W0:E0] = w
        ir[I_GROUND] = 1 if ground else 0


def step(rows: ControlRows, dt_s: float, every: int, ticks: int) -> None:
    """Advance every active vehicle by ``ticks`` controller samples of ``every`` RK4 steps of ``dt_s``.

    The new states, rotor speeds, steps taken, status and contact flags are left in ``rows``
    (``x``, ``w``, ``taken``, ``status``, ``on_ground``). A vehicle whose step ends in a crash or
    divergence stops there (``taken`` says how far it got).
    """
    _step_all(rows.f, rows.i, PLANT0, float(dt_s), int(every), int(ticks))
