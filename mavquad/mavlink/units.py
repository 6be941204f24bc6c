"""The wire's units, shared by every message builder: simulated time as time stamps, attitude as a quaternion."""

from __future__ import annotations

import math

__all__ = ["quaternion", "time_boot_ms", "time_usec"]


def time_boot_ms(t_s: float) -> int:
    """Simulated time as ``time_boot_ms`` (uint32, wraps after 49.7 days)."""
    return int(t_s * 1000) & 0xFFFFFFFF


def time_usec(t_s: float) -> int:
    """Simulated time as ``time_usec`` (microseconds since boot)."""
    return int(t_s * 1e6)


def quaternion(phi: float, the: float, psi: float) -> list[float]:
    """ZYX Euler angles (rad) -> [w, x, y, z], body FRD to NED."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(the / 2), math.sin(the / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
