"""The public surface: ``mavquad.__all__`` is what the package exports; the numerics pull in no MAVLink or clock."""

from __future__ import annotations

import subprocess
import sys

import mavquad


def test_all_is_sorted_and_complete():
    assert mavquad.__all__ == sorted(mavquad.__all__)
    for name in mavquad.__all__:
        assert hasattr(mavquad, name), name


def test_numerics_import_no_mavlink_or_sockets():
    code = ("import sys, mavquad, mavquad.simulate, mavquad.autopilot.vehicle; "
            "bad = [m for m in ('pymavlink', 'mavsdk', 'mavquad.mavlink', 'mavquad.clock') if m in sys.modules]; "
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout.strip()
    assert out == "", f"numerical layers imported: {out}"
