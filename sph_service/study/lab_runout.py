"""Lab runout rows of the accuracy-cost study (issue 12): the collapse runout error
against the laboratory scaling, beside what the run cost.

Group ``lab runout`` (setup ``lab``): collapses of the lab-scale ``contact`` scenes
(sph_service.contact.lab_scenes: glass beads, the contact effects with the [contact]
table of docs/contact.md sec. 7, c_s of eq. 25 for the column's height), measured only on
the collapse (no hydrostatic check, no resting column: their cost is the collapse's).

* ``lab_small``: a small column, 10 grains a layer, a = 1 (120 grains): cheap, in the
  quick set and the tests; ``lab_small_cu_0.1`` and ``lab_small_reference`` (C_u = 0.05)
  the same with smaller time steps: the fine-step reference of the runout error
  (``runout_error``, analysis.add_collapse_errors). c_s is not raised for the reference
  as it is for the paper's rows: with the contact effects c_s sets the contact stiffness
  (k_eq ~ m c_s^2/d^2, docs/contact.md sec. 2), i.e. the physics.
* ``lab_a0.5``: the lab column of docs/collapse.md, a = 0.5, 40 grains a layer (920
  grains, seed 1), full study only (the lab series' same case: 23-26 s CPU, 69-83 s wall
  at load 2-5, docs/collapse/lab_series.json).

Each row: the deposit front (L_inf - L_i)/L_i at t_gate + ``Durations.lab_tau`` tau (the lab
series' end), the rods' scaling at the built a (3.25 a^0.96 / 3.80 a^0.73, arXiv:1512.05180,
the family of 2D discs) and the signed relative deviation from it (``runout_vs_rods``;
``rods_in_range`` false where a lies below the fit's 0.65 < a, as for ``lab_a0.5``: there the
value extrapolates the fit and the family states H_inf = H_i instead, docs/collapse.md),
the same against Lube et al. 2005 for reference (``runout_vs_lube``), farthest grain over
front, rest, the final kinetic energy's share outside the deposit, and the cost: CPU
seconds of the collapse, per simulated second and per particle-step.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

#: the study's group of these rows
LAB_GROUP = "lab runout"
#: the untimed warm-up collapse before each timed one: gate at WARM_GATE [s], end WARM_TAU
#: [tau] after it (the tiny durations' values; skipped when the row itself is that short)
WARM_GATE = 0.01
WARM_TAU = 0.05


def lab_configurations() -> list:
    """The lab runout rows (module docstring)."""
    from .configs import Config

    small = ("contact", 1.0, 10, 1)  # variant, a, grains a layer, jitter seed
    ref = ("lab_small_reference",)
    return [
        Config("lab_small", LAB_GROUP, "lab contact scene, 10 grains a layer, a = 1 (120 grains), C_u = 0.2",
               setup="lab", lab=small, ref=ref),
        Config("lab_small_cu_0.1", LAB_GROUP, "lab_small with C_u = 0.1", {"integrator.courant": 0.1},
               setup="lab", lab=small, ref=ref),
        Config("lab_small_reference", LAB_GROUP, "lab_small with C_u = 0.05 (fine-step reference)",
               {"integrator.courant": 0.05}, setup="lab", lab=small, ref=ref),
        Config("lab_a0.5", LAB_GROUP, "lab contact column a = 0.5, 40 grains a layer (920 grains), seed 1",
               setup="lab", lab=("contact", 0.5, 40, 1), ref=()),
    ]  # fmt: skip


def lab_numbers(cfg) -> dict:
    """lab_scenes.scene_numbers of the row's column (grains, gate time, tau, ...)."""
    from ..contact import lab_scenes as lab

    variant, a, per_layer, _ = cfg.lab
    return lab.scene_numbers(float(a), int(per_layer), lab.DAMPING[variant])


def lab_collapse_scene(cfg, dur):
    """The row's lab scene with the gate at ``dur.lab_gate`` (None: the scene's own,
    max(0.4 s, 40 H_i/c_s)) and the end ``dur.lab_tau`` tau after it, plus the row's
    overrides."""
    import tomllib

    from ..contact import lab_scenes as lab
    from ..scene import load_scene

    variant, a, per_layer, seed = cfg.lab
    _, text, num = lab.scene_toml(variant, float(a), int(seed), int(per_layer))
    gate = num["gate_time"] if dur.lab_gate is None else dur.lab_gate
    # to the TOML's 4 digits: at the full durations the lab series' scene exactly
    over = {"gate.open_time": round(gate, 4), "end_time": round(gate + dur.lab_tau * num["tau"], 4), **cfg.over}
    return load_scene(tomllib.loads(text), over)


def measure_lab(cfg, dur) -> dict:
    """One lab runout row (module docstring): the collapse (measure.collapse) and the
    runout against the laboratory scalings, with its cost."""
    from ..contact.lab_scalings import rods_statement, runout_2d_rods, runout_lube_2005
    from .measure import collapse

    row: dict = {"name": cfg.name, "group": cfg.group, "change": cfg.change, "setup": cfg.setup, "ppd": cfg.ppd,
                 "status": "ok", "load_average": os.getloadavg()[0]}  # fmt: skip
    w0, c0 = time.perf_counter(), time.thread_time()
    if dur.lab_tau > WARM_TAU:
        # compile (or load) everything the collapse runs -- the gate's opening and the contact
        # pass compile on their first use, after Simulation.initialise -- so that the timed
        # collapse's cost excludes compilation on a cold numba cache too (measured: the first
        # lab row's CPU 7.8 s cold against 0.8 s warm, the same results to the digit)
        collapse(cfg, replace(dur, lab_gate=WARM_GATE, lab_tau=WARM_TAU))
    got = collapse(cfg, dur)
    row.update(got)
    row["n_particles"] = int(lab_numbers(cfg)["grains"])
    if got["collapse_status"] == "done":
        L_i, H_i = got["initial_runout"], got["initial_height"]
        a = H_i / L_i
        front = (got["runout_front"] - L_i) / L_i
        rods, lube = float(runout_2d_rods(a)), float(runout_lube_2005(a))
        sim_time = got["collapse_end_time"]
        row.update(aspect_ratio=a, normalised_runout_front=front, normalised_runout_farthest=(
            got["runout_farthest"] - L_i) / L_i, scaling_rods=rods, scaling_lube=lube, runout_vs_rods=front / rods - 1.0,
            runout_vs_lube=front / lube - 1.0, farthest_over_front=(got["runout_farthest"] - L_i) / (
                got["runout_front"] - L_i) if got["runout_front"] > L_i else math.inf,
            collapse_cpu_per_sim_s=got["collapse_cpu_s"] / max(sim_time, 1e-12))  # fmt: skip
        row["rods_in_range"] = rods_statement(a)["in_range"]
    w1, c1 = time.perf_counter(), time.thread_time()
    row["total_wall_s"], row["total_cpu_s"] = w1 - w0, c1 - c0
    return row


#: the lab runout table: runout against the laboratory beside the cost
LAB_COLUMNS = [
    ("name", "config", "{}"), ("collapse_status", "status", "{}"), ("n_particles", "N", "{}"),
    ("aspect_ratio", "a", "{:.3f}"), ("normalised_runout_front", "front (L-L_i)/L_i", "{:.3f}"),
    ("scaling_rods", "rods", "{:.2f}"), ("runout_vs_rods", "vs rods %", "pct"),
    ("rods_in_range", "rods' fit range (0.65 < a)", "{}"),
    ("runout_vs_lube", "vs Lube %", "pct"), ("runout_error", "vs fine step %", "pct"),
    ("collapse_reference", "fine step", "{}"), ("farthest_over_front", "farthest / front", "{:.2f}"),
    ("came_to_rest", "rest", "{}"), ("kinetic_end_outside", "KE outside [N m g d]", "{:.2g}"),
    ("collapse_cpu_s", "CPU s", "{:.3g}"), ("collapse_cpu_per_sim_s", "CPU s / sim s", "{:.3g}"),
    ("collapse_particle_steps_per_cpu_s", "M part-steps / CPU s", "M"), ("load_average", "load", "{:.1f}"),
]  # fmt: skip


def lab_table(rows) -> str:
    """The group ``lab runout``'s rows (LAB_COLUMNS)."""
    from .report import rows_table

    return rows_table([r for r in rows if r.get("group") == LAB_GROUP], LAB_COLUMNS)
