"""Parameter files: the shipped ones load; bad ones are rejected with the file and key named."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mavquad.params import ParamsError, load_controller, load_vehicle, params_dir

GOOD = (params_dir() / "vehicles" / "paper_l1.toml").read_text()


def test_shipped_files_load():
    for f in sorted((params_dir() / "vehicles").glob("*.toml")):
        v = load_vehicle(f)
        assert v.gravity_m_s2 == 9.81 and v.mass_kg == 4.0
    for f in sorted((params_dir() / "controllers").glob("*.toml")):
        load_controller(f)


def test_table1_values():
    v1, v2 = load_vehicle("paper_l1"), load_vehicle("paper_l2")
    assert v1.inertia_kg_m2 == (0.05, 0.05, 0.10)
    assert (v1.frame.arm_length_m, v2.frame.arm_length_m) == (0.315, 1.0)


def test_rtb_derived_constants_match_mdl_quadrotor():
    r = load_vehicle("rtb_quadrotor").rotor
    assert r.thrust_factor == pytest.approx(1.3233618e-5, rel=1e-7)
    assert r.torque_factor == pytest.approx(1.0697152e-7, rel=1e-7)
    assert r.lock_number == pytest.approx(2.6780895, rel=1e-7)


@pytest.mark.parametrize("old,new,message", [
    ("mass_kg = 4.0", "mass_kg = 4.0\nmass_lb = 8.8", "unknown key 'mass_lb'"),
    ("mass_kg = 4.0\n", "", "vehicle.mass_kg: missing"),
    ("mass_kg = 4.0", 'mass_kg = "heavy"', "vehicle.mass_kg: expected a number"),
    ("mass_kg = 4.0", "mass_kg = nan", "vehicle.mass_kg: must be finite"),
    ("mass_kg = 4.0", "mass_kg = -4.0", "vehicle.mass_kg: must be positive"),
    ("[0.05, 0.05, 0.10]", "[0.05, 0.0, 0.10]", "vehicle.inertia_kg_m2[1]: must be positive"),
    ("[0.05, 0.05, 0.10]", "[0.05, 0.05]", "vehicle.inertia_kg_m2: expected a list of 3"),
    ('layout = "x"', 'layout = "hexa"', "vehicle.frame.layout: must be one of"),
    ("blade_count = 2", "blade_count = 2.5", "vehicle.rotor.blade_count: expected an integer"),
    ("radius_m = 0.165", "radius_m = inf", "vehicle.rotor.radius_m: must be finite"),
    ("[vehicle]", "[vehicles]", "unknown table 'vehicles'"),
    ("mass_kg = 4.0", "mass_kg = = 4", "not valid TOML"),
])
def test_bad_vehicle_files_are_rejected_naming_file_and_key(tmp_path: Path, old, new, message):
    assert old in GOOD
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ParamsError) as info:
        load_vehicle(bad)
    assert str(bad) in str(info.value) and message in str(info.value)


def test_bad_controller_kind_rejected(tmp_path: Path):
    text = (params_dir() / "controllers" / "paper_pd.toml").read_text().replace('mixer = "exact"', 'mixer = "magic"')
    bad = tmp_path / "c.toml"
    bad.write_text(text)
    with pytest.raises(ParamsError, match=r"controller\.mixer: must be one of"):
        load_controller(bad)


def test_missing_file_is_one_line():
    with pytest.raises(ParamsError, match="no such file"):
        load_vehicle("/nonexistent/vehicle.toml")


def test_cli_reports_a_bad_file_in_one_line(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("mass_kg = 4.0", "mass_kg = 0.0"))
    proc = subprocess.run([sys.executable, "-m", "mavquad", "sim", "--params", str(bad), "--duration", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "mass_kg: must be positive" in lines[0], proc.stderr
