"""The co-simulation adapter, tested directly (docs/cosimulation.md): communication
points, the gate, inputs, outputs, state round trips, divergence and refused values.
The built FMU under fmpy and other masters is in test_fmu.py.

Times are shortened from the paper's protocol (settle 0.6 s) to keep the file fast; the
scene structure is the shipped one, so numba compiles it once.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sph_service.cosim import CoSimError, CoSimulation, StepDiverged, describe, markdown_table
from sph_service.cosim.variables import OUTPUTS, VARIABLES
from sph_service.engine import metrics as mx
from sph_service.engine import stepper as st
from sph_service.runner import frame_scalars

SCENE = "paper_collapse"
D = 0.016  # grain diameter of the paper's scene [m]
DOCS = Path(__file__).resolve().parents[1] / "docs" / "cosimulation.md"


def started(**parameters) -> CoSimulation:
    cs = CoSimulation(SCENE, **parameters)
    cs.exit_initialisation()
    return cs


# ====================================================================== the adapter
def test_variables_table_drives_the_docs():
    names = [v.name for v in VARIABLES]
    assert len(names) == len(set(names))
    for v in VARIABLES:
        assert v.unit and v.description, v.name
        assert v.causality in ("parameter", "input", "output")
        assert (v.start is None) == (v.causality == "output"), v.name
    json.dumps(describe())  # a remote master gets it as JSON
    assert markdown_table() in DOCS.read_text(), "regenerate the table: sph-service fmu variables --markdown"


def test_steps_land_exactly_on_communication_points():
    cs = started(settling_time=0.01)
    assert cs.get("sim_time") == 0.0
    t, steps = 0.0, 0
    for h in (0.0013, 0.007, 0.0005, 0.011, 0.02, 1e-6):
        cs.do_step(t, h)
        t = t + h
        assert cs.time == t and cs.get("sim_time") == t  # bit for bit
        assert cs.get("steps") > steps
        steps = cs.get("steps")
    # the settling time inside a step is landed on too (relaxation ends there)
    assert cs.sim.params[st.P_RELAX_UNTIL] == 0.01
    with pytest.raises(CoSimError, match="starts at"):
        cs.do_step(t + 0.001, 0.001)
    with pytest.raises(CoSimError, match="h > 0"):
        cs.do_step(t, 0.0)


def test_gate_opening_releases_the_column_only_after_settling():
    cs = started(settling_time=0.03)
    runout0 = cs.get("runout")
    cs.set("gate_opening", 1.0)  # asked at once, in effect from the settling time
    for _ in range(3):
        cs.do_step(cs.time, 0.01)
        assert cs.get("runout") < runout0 + 0.01 * D
    assert not cs.sim.gate_open  # at t = 0.03: it opens with the next step
    for _ in range(8):
        cs.do_step(cs.time, 0.01)
    assert cs.sim.gate_open
    assert cs.get("runout") > runout0 + 0.5 * D
    assert cs.get("com_x") > cs.sim.meta.column_width / 2 + 0.05 * D

    partial = started(settling_time=0.0)
    partial.set("gate_opening", 0.25)
    partial.do_step(0.0, 0.001)
    gate = partial.sim.walls[partial.sim.meta.gate_index]
    assert gate[st.W_ACTIVE] == 1.0 and gate[st.W_YLOW] == pytest.approx(0.25 * partial.sim.dom_hi[1])  # measured 0


def test_tilt_gravity_and_wall_inputs_take_effect():
    cs = started(settling_time=0.0)
    cs.set("gate_opening", 1.0)
    for _ in range(4):
        cs.do_step(cs.time, 0.01)
    state = cs.get_state()
    tau, theta = 0.02, 30.0
    moved = {}
    for tilt in (0.0, theta, -theta):
        cs.set_state(state)
        cs.set("tilt_angle", tilt)
        v0 = cs.sim.v[:, 0].mean()
        x0 = cs.get("com_x")
        for _ in range(4):
            cs.do_step(cs.time, tau / 4)
        moved[tilt] = (cs.get("com_x") - x0, cs.sim.v[:, 0].mean() - v0)
        a = math.radians(tilt)
        assert cs.sim.params[st.P_G0 : st.P_G0 + 2] == pytest.approx([9.81 * math.sin(a), -9.81 * math.cos(a)])
    # mean horizontal acceleration from the tilt: g sin(theta), less what walls and floor take
    free = 9.81 * math.sin(math.radians(theta)) * tau
    for sign in (1.0, -1.0):
        dv = sign * (moved[sign * theta][1] - moved[0.0][1])
        dx = sign * (moved[sign * theta][0] - moved[0.0][0])
        assert 0.3 * free < dv < 1.1 * free
        assert 0.3 * free * tau / 2 < dx < 1.1 * free * tau / 2

    cs.set_state(state)
    cs.set("gravity_y", -19.62)
    cs.do_step(cs.time, 0.001)
    assert cs.sim.params[st.P_G0 + 1] == -19.62

    piston = started(settling_time=0.0, moving_wall="right")
    right = piston.sim.meta.wall_names.index("right")
    x_wall = float(piston.sim.walls[right, st.W_POS])
    piston.set("wall_velocity", -1.5)
    piston.do_step(0.0, 0.01)
    assert piston.sim.walls[right, st.W_POS] == pytest.approx(x_wall - 0.015, abs=1e-12)  # round-off: measured 7e-16 m


def test_outputs_are_the_engines_own_metrics():
    cs = started(settling_time=0.0)
    cs.set("gate_opening", 1.0)
    cs.do_step(0.0, 0.05)
    sim, out = cs.sim, cs.outputs()
    sc = frame_scalars(sim)
    x = sim.x
    assert out["sim_time"] == sim.time == 0.05
    assert out["kinetic_energy"] == sim.energy()["kinetic"] == sc["kinetic_energy"] > 0
    assert out["runout"] == mx.runout(x, D)
    assert out["deposit_front"] == mx.deposit_front(x, D)[0]
    assert out["height"] == mx.height(x, D)
    assert out["max_speed"] == sc["max_speed"]
    assert out["max_bottom_pressure"] == sim.bp[: sim.n_fixed].max() > 0
    assert (out["com_x"], out["com_y"]) == pytest.approx(tuple(x.mean(axis=0)), rel=1e-15)
    assert out["n_particles"] == sim.n == 110 and out["steps"] == sim.step and out["diverged"] is False
    assert set(out) == {v.name for v in OUTPUTS}


def test_state_round_trip_continues_bit_identically():
    cs = started(settling_time=0.0)
    cs.set("gate_opening", 1.0)
    cs.do_step(0.0, 0.03)
    state = cs.get_state()
    cs.do_step(0.03, 0.02)
    first = cs.outputs()
    x_first = cs.sim.x.copy()
    cs.set_state(state)
    assert cs.time == 0.03
    cs.do_step(0.03, 0.02)
    assert cs.outputs() == first
    assert np.array_equal(cs.sim.x, x_first)
    other = CoSimulation("paper_hydrostatic")
    with pytest.raises(CoSimError, match="state is of scene"):
        other.set_state(state)


def test_divergence_rolls_back_and_names_the_cause():
    cs = started(settling_time=0.0)
    cs.do_step(0.0, 0.01)
    before = cs.outputs()
    cs.set("gravity_y", -5000.0)  # a valid input the grains cannot survive: through the floor
    with pytest.raises(StepDiverged, match=r"diverged at step \d+, t = .* grain \d+: grain left the domain") as info:
        cs.do_step(0.01, 0.02)
    assert info.value.time == 0.01 and cs.time == 0.01
    assert cs.get("diverged") is True
    after = cs.outputs()
    assert after.pop("diverged") is True and before.pop("diverged") is False
    assert after == before
    cs.set("gravity_y", -9.81)
    cs.do_step(0.01, 0.01)
    assert cs.get("diverged") is False and cs.time == 0.02


def test_invalid_values_are_refused_and_not_taken():
    cs = CoSimulation(SCENE, settling_time=0.0)
    for name, value, why in [
        ("gate_opening", 1.5, "above the maximum"),
        ("gate_opening", float("nan"), "finite"),
        ("tilt_angle", -120.0, "below the minimum"),
        ("gravity_y", "down", "expected a number"),
        ("no_such", 1.0, "no such variable"),
        ("runout", 1.0, "output"),
        ("scene", 3, "expected a string"),
        ("mu", -0.5, "below the minimum 0"),  # only the placeholder -1 is negative
        ("settling_time", -2.0, "below the minimum 0"),
        ("sound_speed", float("nan"), "finite"),
        ("max_substeps", 2.5, "whole number"),
    ]:
        with pytest.raises(CoSimError, match=why):
            cs.set(name, value)
    cs.exit_initialisation()
    assert cs.get("gate_opening") == 0.0 and cs.get("tilt_angle") == 0.0
    with pytest.raises(CoSimError, match="fixed after initialisation"):
        cs.set("sound_speed", 30.0)
    with pytest.raises(CoSimError, match="exceeds the sound speed"):
        cs.set("wall_velocity", 61.0)
    cs.set("gate_opening", 0.5)
    cs.do_step(0.0, 0.001)
    with pytest.raises(CoSimError, match="cannot be lowered"):
        cs.set("gate_opening", 0.2)
    with pytest.raises(CoSimError, match="not an input"):
        cs.step({"tilt_angle": 5.0, "sound_speed": 1.0}, 0.001)
    assert cs.get("tilt_angle") == 0.0  # nothing of a refused step() was taken
    for params, why in [
        ({"scene": "no_such_scene"}, "unknown shipped scene"),
        ({"scene": "collapse_3d"}, "2D scenes"),
        ({"overrides": "material.sound_speed=-1"}, "sound_speed"),
        ({"moving_wall": "roof"}, "no wall 'roof'"),
    ]:
        bad = CoSimulation(**{"scene": SCENE, **params})
        bad.values["wall_velocity"] = 0.1 if "moving_wall" in params else 0.0
        with pytest.raises(CoSimError, match=why):
            bad.exit_initialisation()


def test_a_step_past_its_bound_is_refused_and_rolled_back_bit_identically():
    """h = 1e300 or 1e3 would run for ever: max_substeps / max_step_wall_time stop the
    step, the state is the step's start to the last bit, and the next step is the one
    an unbounded run takes."""
    from sph_service.cosim.adapter import StepTooLong

    cs = started(settling_time=0.0, max_substeps=300)
    cs.set("gate_opening", 1.0)
    cs.do_step(0.0, 0.005)
    before, x0 = cs.outputs(), cs.sim.x.copy()
    with pytest.raises(StepTooLong, match=r"more than max_substeps = 300 .* rolled back to t = 0.005 s") as info:
        cs.do_step(0.005, 1e300)
    assert info.value.time == 0.005 and cs.outputs() == before and np.array_equal(cs.sim.x, x0)
    cs.do_step(0.005, 0.005)
    free = started(settling_time=0.0)
    free.set("gate_opening", 1.0)
    free.do_step(0.0, 0.005)
    free.do_step(0.005, 0.005)
    assert cs.outputs() == free.outputs() and np.array_equal(cs.sim.x, free.sim.x)

    slow = started(settling_time=0.0, max_step_wall_time=0.05)
    with pytest.raises(StepTooLong, match=r"longer than max_step_wall_time = 0.05 s"):
        slow.do_step(0.0, 1e3)
    assert slow.time == 0.0 and slow.get("steps") == 0
