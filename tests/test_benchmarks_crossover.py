"""benchmarks/serial_crossover.py (where simulation.SERIAL_BELOW should lie): its two runs
of a tank, the stepper's serial twin and its parallel compilation, make the same steps.
Both loop over the grains with the same per-grain sums in the same order (only the
bookings' reductions, acc[], are summed in another order), so their positions and
velocities after the timed steps must be identical bit for bit; the benchmark reports
that (``same_state``) beside its timings, and its tank has the size it was asked for."""

import os
import sys

import numba

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import serial_crossover  # noqa: E402


def test_tank_shape_holds_about_n_grains():
    for n in (500, 1000, 4000, 16000):
        per_layer, layers = serial_crossover.tank_shape(n)
        assert abs(per_layer * layers - n) <= per_layer, (n, per_layer, layers)  # within one layer
    assert serial_crossover.tank_shape(1000) == (40, 25)  # engine.py's 10^3 tank


def test_serial_twin_and_parallel_loop_make_the_same_steps():
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    row = serial_crossover.crossover(120, threads, rounds=2, steps=20)
    assert row["same_state"]
    assert 100 <= row["n"] <= 140 and row["threads"] == threads and row["steps_per_round"] == 20
    assert row["ns_per_particle_step_serial"] > 0 and row["ns_per_particle_step_parallel"] > 0


def test_a_scene_cut_to_n_grains_keeps_its_layers_width_and_effects():
    """--scene: the a = 2 lab column (40 grains a layer, the contact effects) cut to about
    N grains by its layers; its effects and grains per layer unchanged."""
    from sph_service.scene import load_scene

    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "sweeps",
                       "lab_series", "lab_contact_a2.toml")  # fmt: skip
    full = load_scene(src)
    cut = serial_crossover.scene_cut(src, 400)
    assert cut.geometry.per_layer == full.geometry.per_layer == 40 and cut.geometry.layers == 10
    assert cut.effects == full.effects and "tangential_spring" in cut.effects


def test_contact_scenes_run_the_parallel_loop_from_fewer_grains():
    """stepper.serial_below: 4000 grains for the resting-tank kind of scene, 1000 once the
    contact pass runs (its grain step is ~8x dearer; measured crossover below 1000,
    benchmarks/results/serial_crossover_contact.json). The lab contact column of a = 1
    (1,880 grains) gets the parallel loop, the paper column (110) and a 1,880-grain column
    without contact effects the serial one."""
    import tomllib

    from sph_service.assembly import build_simulation
    from sph_service.contact import lab_scenes as lab
    from sph_service.engine import stepper as st
    from sph_service.scene import load_scene

    contact = build_simulation(load_scene(tomllib.loads(lab.scene_toml("contact", 1, 1, 40)[1])))
    friction = build_simulation(load_scene(tomllib.loads(lab.scene_toml("friction", 1, 1, 40)[1])))
    assert contact.n == friction.n == 1880
    assert st.serial_below(contact.spec) == st.SERIAL_BELOW_CONTACT == 1000 and contact.parallel
    assert st.serial_below(friction.spec) == st.SERIAL_BELOW == 4000 and not friction.parallel
