"""The batched engine (``mavquad.batch``): the single-flight loop's numbers per row, hover held, flat memory,
and ``advance_batch`` as N calls of ``models.kernels.advance``."""

from __future__ import annotations

import dataclasses
import pickle
import tracemalloc

import numpy as np
import pytest

from mavquad.batch import _COLUMNS, SUMMARY_DTYPE, Batch, FlightConfig, advance_batch, config_from_run, pack, run
from mavquad.closed_loop import SUMMARY_FIELDS
from mavquad.control.controllers import build_controller
from mavquad.control.reference import WaypointReference
from mavquad.experiment import paper_runs, study_runs
from mavquad.models import build_model
from mavquad.models import kernels as mk
from mavquad.params import load_controller, load_vehicle
from mavquad.simulate import EndReason
from mavquad.state import hover_state

from .conftest import with_frame
from .flights import CONTROLLERS, MIXERS, assert_same_summary, assert_same_trajectory, fly_config, random_config

RUNS = {s.name: s for s in paper_runs() + study_runs()}


def _mixed_configs() -> list[FlightConfig]:
    """The paper's runs, random flights of every law, mixer and model, and each kind of crash; some logged."""
    rng = np.random.default_rng(10)
    configs = [config_from_run(s) for s in RUNS.values()]
    configs += [random_config(rng, str(rng.choice(["simple", "full"])), controller, mixer, duration_s=2.0)
                for controller in CONTROLLERS for mixer in MIXERS]
    base = config_from_run(RUNS["model1_l1"], duration_s=2.0)
    falling, tumbling = base.x0.copy(), base.x0.copy()
    falling[2], falling[8] = -0.5, 8.0
    tumbling[9:12] = 1e160
    configs += [dataclasses.replace(base, x0=falling), dataclasses.replace(base, x0=tumbling),
                config_from_run(RUNS["model2_l2"], controller_rate_hz=250.0)]
    return [dataclasses.replace(c, log_rate_hz=50.0) if i % 5 == 0 else c for i, c in enumerate(configs)]


@pytest.mark.parametrize("parallel", [False, True])
def test_batch_rows_equal_the_single_flight_loop(parallel):
    """A mixed batch (models, laws, mixers, steps, rates, references of different lengths, crashes of every
    kind): each row is ``fly``'s summary and each logged flight ``fly``'s trajectory."""
    configs = _mixed_configs()
    result = run(pack(configs), parallel=parallel)
    assert result.summary.dtype == SUMMARY_DTYPE and len(result) == len(configs)
    assert set(result.trajectories) == set(range(0, len(configs), 5))
    outcomes = {result.flight(i).outcome for i in range(len(configs))}
    assert outcomes == set(EndReason) - {EndReason.CRASH_COLLISION}  # collisions need a fleet (test_fleet)
    for i, c in enumerate(configs):
        alone = fly_config(c)
        row = result.flight(i)
        assert_same_summary(row, alone)
        if c.log_rate_hz is not None:
            assert_same_trajectory(row.trajectory, fly_config(c).trajectory)


@pytest.mark.parametrize("model", ["simple", "full"])
@pytest.mark.parametrize("vehicle", ["paper_l1", "paper_l2"])
@pytest.mark.parametrize("layout", ["x", "plus"])
def test_hover_is_held_in_the_batch(model, vehicle, layout):
    """Level at rest on the target, paper PD with the exact mixer: the rotors get the hover speeds and the
    vehicle stays there for 10 s, to rounding, in every row of a batch."""
    v = with_frame(load_vehicle(vehicle), layout=layout)
    m = build_model(model, v)
    ctrl = build_controller(load_controller("paper_pd"), v)
    configs = [FlightConfig(model=m, controller=ctrl, reference=WaypointReference(((0.0, pos, yaw),)),
                            x0=hover_state(pos, yaw), duration_s=10.0, log_rate_hz=1.0)
               for pos, yaw in (((0.0, 0.0, -2.0), 0.0), ((3.0, -1.0, -5.0), 1.0), ((-2.0, 4.0, -1.0), -2.5))]
    result = run(pack(configs))
    s = result.summary
    assert np.all(s["outcome"] == 0) and np.all(s["end_time_s"] == 10.0)
    assert np.all(s["max_error_m"] < 1e-9) and np.all(s["max_tilt_deg"] < 1e-9) and np.all(s["saturated_s"] == 0)
    for r in result.trajectories.values():
        np.testing.assert_allclose(r.w, np.broadcast_to(m.hover_speeds(), r.w.shape), rtol=1e-9)
        np.testing.assert_allclose(r.x[:, 6:], 0.0, atol=1e-9)


def test_summary_memory_is_flat_in_flight_length_and_per_flight_in_n():
    """Summary only: 10x longer flights give the same output and allocate no more; twice the flights, twice
    the output. A logged flight is what grows (the control case)."""
    base = config_from_run(RUNS["m2_rvc3_l1"], duration_s=2.0)

    def measure(configs):
        batch = pack(configs)
        run(batch, parallel=False)  # anything loaded or compiled on a first call is not the batch's memory
        tracemalloc.start()
        result = run(batch, parallel=False)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        size = result.summary.nbytes + sum(r.x.nbytes + r.t.nbytes + r.w.nbytes for r in result.trajectories.values())
        return result, size, peak

    _, short_size, short_peak = measure([base] * 4)
    long, long_size, long_peak = measure([dataclasses.replace(base, duration_s=20.0)] * 4)
    assert long.summary["end_time_s"].tolist() == [20.0] * 4 and not long.trajectories
    assert long_size == short_size and long_peak <= short_peak
    _, double_size, _ = measure([base] * 8)
    assert double_size == 2 * short_size
    _, logged_size, logged_peak = measure([dataclasses.replace(base, duration_s=20.0, log_rate_hz=100.0)] * 4)
    assert logged_size > 10 * short_size and logged_peak > 10 * short_peak


def test_batch_checks_its_arrays():
    batch = pack([config_from_run(RUNS["model1_l1"])] * 2)
    with pytest.raises(ValueError, match=r"Batch\.plant"):
        dataclasses.replace(batch, plant=batch.plant[:, :5])
    with pytest.raises(ValueError, match=r"Batch\.x0"):
        dataclasses.replace(batch, x0=batch.x0[:1])
    with pytest.raises(ValueError, match="n_knots"):
        dataclasses.replace(batch, n_knots=batch.n_knots + 10)
    x0 = batch.x0.copy()
    x0[1, 4] = np.inf
    knots = batch.knots.copy()
    knots[0, 2, 0] = knots[0, 1, 0]  # two knots at one time
    for name, value in (("kind", [1, 3]), ("law", [0, 2]), ("profile", [-1, 0]), ("dt", [1e-3, 0.0]),
                        ("every", [0, 1]), ("n_ticks", [-1, 5]), ("log_every", [0, -1]), ("x0", x0), ("knots", knots)):
        with pytest.raises(ValueError, match=rf"Batch\.{name}: invalid in flight"):
            dataclasses.replace(batch, **{name: value})
    assert len(run(pack([]))) == 0
    assert run(pack([]), parallel=False).summary.dtype.names == SUMMARY_FIELDS
    assert Batch(**{f.name: getattr(batch, f.name) for f in dataclasses.fields(batch)}).steps().tolist() == [20_000] * 2


def test_a_selection_flies_as_its_rows_did_and_a_batch_pickles():
    """Chunks of a batch (what a distributed sweep sends to its workers) give the rows of the whole."""
    batch = pack([config_from_run(s, duration_s=1.0) for s in RUNS.values()])
    whole = run(batch, parallel=False).summary
    np.testing.assert_array_equal(run(batch.select(slice(3, 9))).summary, whole[3:9])
    np.testing.assert_array_equal(run(batch.select([7, 0, 7])).summary, whole[[7, 0, 7]])
    np.testing.assert_array_equal(run(pickle.loads(pickle.dumps(batch.select(whole["outcome"] == 0)))).summary,
                                  whole[whole["outcome"] == 0])
    assert tuple(f.name for f in dataclasses.fields(Batch)) == tuple(_COLUMNS)  # the compiled runner's order


def _fleet(rng, count):
    """Vehicles of both models, hovering, falling, on the ground, tumbling, with per-vehicle plants."""
    vehicles = [with_frame(load_vehicle("paper_l1"), layout="plus"), load_vehicle("paper_l2"),
                load_vehicle("rtb_quadrotor")]
    models = [build_model(str(rng.choice(["simple", "full"])), vehicles[i % 3]) for i in range(count)]
    x = np.array([hover_state((0.0, 0.0, -float(rng.uniform(0.2, 10)))) for _ in range(count)])
    x[:, 3:5] = rng.normal(0, 0.1, (count, 2))
    x[:, 6:] = rng.normal(0, 1.0, (count, 6))
    w = np.array([m.hover_speeds() * rng.uniform(0.0, 1.5, 4) for m in models])
    w[1::5] = 0.0  # falling from 0.5 m: an impact
    x[1::5, 2], x[1::5, 8] = -0.5, 3.0
    x[::7, 2] = 0.0  # on the ground
    on_ground = x[:, 2] >= 0.0
    kinds = np.array([m.kind for m in models])
    plants = np.array([m.plant for m in models])
    return kinds, x, w, plants, on_ground


def test_advance_batch_is_n_calls_of_advance():
    rng = np.random.default_rng(3)
    kinds, x, w, plants, on_ground = _fleet(rng, 60)
    contact = np.array([1.0, 2.0, np.cos(np.radians(30)), np.cos(np.radians(80))])
    for n in (1, 4, 400):
        x_new, taken, status, ground = advance_batch(kinds, x, w, plants, 1e-3, n, on_ground, contact)
        for i in range(len(x)):
            xi, ti, si, gi = mk.advance(int(kinds[i]), x[i], w[i], plants[i], 1e-3, n, bool(on_ground[i]), contact)
            np.testing.assert_array_equal(x_new[i], xi)
            assert (taken[i], status[i], ground[i]) == (ti, si, gi)
    assert {mk.STATUS_OK, mk.STATUS_IMPACT, mk.STATUS_ATTITUDE} <= set(status.tolist())  # n = 400 ends some


def test_advance_batch_holds_a_hovering_fleet_and_broadcasts_shared_inputs():
    m = build_model("full", with_frame(load_vehicle("paper_l1"), layout="plus"))
    x = np.array([hover_state((float(i), 0.0, -3.0), 0.1 * i) for i in range(5)])
    x_new, taken, status, ground = advance_batch(m.kind, x, np.tile(m.hover_speeds(), (5, 1)), m.plant, 1e-3, 250,
                                                 False, np.array([1.0, 2.0, 0.8, 0.2]))
    assert taken.tolist() == [250] * 5 and status.tolist() == [mk.STATUS_OK] * 5 and not ground.any()
    np.testing.assert_allclose(x_new, x, atol=1e-9)
    with pytest.raises(ValueError, match="x must be"):
        advance_batch(m.kind, x[:, :6], np.zeros((5, 4)), m.plant, 1e-3, 1, False, np.zeros(4))
