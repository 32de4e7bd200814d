"""Which figure comes from which stored result: one entry per figure.

To add a figure: write (or reuse) a renderer in :mod:`.figures` that turns the result
JSON into markdown, add one entry here, and put ``<!-- generated:NAME -->`` and
``<!-- end:NAME -->`` where the figure goes. Sources are paths relative to the
repository root; a result file is read once per run.

A figure whose benchmark has not been stored yet names the ``command`` that stores it:
until its result file exists the figure renders as "(not yet measured: `command`)",
so a doc never shows a number that no stored result backs; once the file is stored,
``python -m sph_service.docs`` puts the figure in and ``--check`` holds it there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from . import bench as b
from . import contact_sensitivity as cs
from . import figures as f
from . import hydro as h
from . import lab


@dataclass(frozen=True)
class Figure:
    """A figure: its result file and the function turning that file's JSON into markdown."""

    source: str
    render: Callable[[Any], str]
    description: str = ""
    command: str = ""  # the command that stores ``source`` (a figure not yet measured)

    def pending(self) -> str:
        """The text shown until ``source`` is stored (one line: fits in a sentence)."""
        return f"(not yet measured: `{self.command}`)"


def Value(source: str, get: Callable[[Any], Any], form: str, description: str = "",  # noqa: N802
          command: str = "") -> Figure:  # fmt: skip
    """A single number in a sentence: ``form.format(get(json))``."""
    return Figure(source, lambda doc: form.format(get(doc)), description, command)


ACCURACY = "docs/accuracy/accuracy.json"
VS_PYSPH = "docs/accuracy/vs_pysph.json"
COLLAPSES = "docs/img/collapse_series.json"
REPOSE = "docs/img/repose.json"
HYDROSTATIC = "docs/accuracy/hydrostatic.json"
HYDRO_ENERGY = "docs/accuracy/hydrostatic_energy.json"
HYDRO_ROUTES = "docs/accuracy/hydrostatic_routes_study.json"
HYDRO_SPREAD = "docs/accuracy/hydrostatic_spread.json"
HYDRO_DRIFT = "docs/accuracy/hydrostatic_drift.json"
LAB = "docs/collapse/lab_series.json"
LAB_SIZE = "benchmarks/results/lab_size_effect_a1.json"
# benchmarks/results/: each stored by the command beside it (run on a quiet machine)
ENGINE_2D = "benchmarks/results/engine_2d.json"
ENGINE_2D_CMD = f"python benchmarks/engine.py --threads 1,2 --repeats 3 --out {ENGINE_2D}"
SKIN_SCAN = "benchmarks/results/skin_scan.json"
SKIN_SCAN_CMD = f"python benchmarks/engine.py --skin-scan 0,0.1,0.2,0.3,0.4 --threads 1,2 --out {SKIN_SCAN}"
ENGINE_3D = "benchmarks/results/engine_3d.json"
ENGINE_3D_CMD = f"python benchmarks/engine.py --dim 3 --threads 1,2 --repeats 3 --out {ENGINE_3D}"
SERVICE_COLLAPSE = "benchmarks/results/service_collapse.json"
SERVICE_COLLAPSE_CMD = f"python benchmarks/service.py --cases collapse --repeats 5 --out {SERVICE_COLLAPSE}"
SERVICE_TANK = "benchmarks/results/service_tank.json"
SERVICE_TANK_CMD = f"python benchmarks/service.py --cases tank --repeats 3 --variants bare,observed --out {SERVICE_TANK}"
LOAD = "benchmarks/results/load.json"
LOAD_CMD = f"python benchmarks/load.py --out {LOAD}"
RESTITUTION = "benchmarks/results/restitution.json"
RESTITUTION_CMD = f"python benchmarks/restitution.py --out {RESTITUTION}"
SWEEP = "benchmarks/results/sweep.json"
SWEEP_CMD = f"python benchmarks/sweep.py --rounds 5 --json {SWEEP}"
COSIM_STEPS = "benchmarks/results/cosim_steps.json"
COSIM_STEPS_CMD = f"python benchmarks/cosim_steps.py --out {COSIM_STEPS}"
PAIR_FASTMATH_AB = "benchmarks/results/pair_fastmath_ab.json"
CONTACT_COST = "benchmarks/results/contact_cost.json"
CONTACT_COST_CMD = f"python benchmarks/contact_cost.py --out {CONTACT_COST}"
CONTACT_SENSITIVITY = "benchmarks/results/contact_sensitivity.json"
CONTACT_SENSITIVITY_CMD = f"python -m sph_service.contact.sensitivity --out {CONTACT_SENSITIVITY}"

REGISTRY: dict[str, Figure] = {
    # docs/accuracy.md
    "accuracy_results": Figure(ACCURACY, f.accuracy_results, "the sweep's main table"),
    "accuracy_friction": Figure(ACCURACY, f.accuracy_friction, "friction rows against their counterparts"),
    "accuracy_lab_runout": Figure(ACCURACY, f.accuracy_lab_runout, "lab runout rows: runout vs the lab scaling and cost"),
    "accuracy_commit": Value(ACCURACY, lambda d: d["commit"], "`{}`", "commit the sweep ran on"),
    "accuracy_wall": Value(ACCURACY, lambda d: d["sweep_wall_s"], "{:.0f} s", "the sweep's wall time"),
    "accuracy_load_start": Value(ACCURACY, lambda d: d["load_average_start"][0], "{:.2f}", "1-min load at start"),
    "accuracy_load_end": Value(ACCURACY, lambda d: d["load_average_end"][0], "{:.2f}", "1-min load at the end"),
    "accuracy_baseline_rate": Value(ACCURACY, lambda d: f.accuracy_row("baseline", "particle_steps_per_cpu_s")(d) / 1e6,
                                    "{:.2f} M", "baseline particle-steps per CPU second"),
    "vs_pysph_table": Figure(VS_PYSPH, f.vs_pysph_table, "this engine and PySPH on the same tank"),
    # docs/hydrostatic.md, docs/accuracy.md (benchmarks/hydrostatic.py, hydrostatic_energy.py)
    "hydrostatic_routes": Figure(HYDROSTATIC, f.hydrostatic_routes, "the column's errors and cost by configuration"),
    "hydrostatic_commit": Value(HYDROSTATIC, lambda d: d["metadata"]["commit"][:12], "`{}`",
                                "commit the hydrostatic benchmark ran on"),
    "hydrostatic_energy": Figure(HYDRO_ENERGY, f.hydrostatic_energy, "unaccounted energy against C_u"),
    "hydrostatic_energy_residual": Figure(HYDRO_ENERGY, h.pair_form_residual,
                                          "the collapse's unaccounted energy split, before the bookings of issue 13"),
    "hydrostatic_energy_factors": Value(HYDRO_ENERGY, h.energy_halving_factors("bottom_particles"), "{}",
                                        "collapse on the bottom row: unaccounted after the gate, ratio per halving"),
    "hydrostatic_energy_factors_gate": Value(HYDRO_ENERGY, h.energy_halving_factors("mirror", "unaccounted_at_gate_Nmgd"),
                                             "{}", "collapse on a mirror floor: unaccounted at the gate, per halving"),
    "hydrostatic_energy_commit": Value(HYDRO_ENERGY, lambda d: d["metadata"]["commit"][:12], "`{}`",
                                       "commit of the energy benchmark's latest run"),
    # docs/hydrostatic.md, "The spread" (benchmarks/hydrostatic_spread.py)
    "hydrostatic_spread": Figure(HYDRO_SPREAD, h.spread_runs, "the check once per perturbation that should not matter"),
    "hydrostatic_spread_maxima": Figure(HYDRO_SPREAD, h.spread_maxima, "maxima over the spread against the targets"),
    "hydrostatic_spread_commit": Value(HYDRO_SPREAD, lambda d: d["metadata"]["commit"][:12], "`{}`",
                                       "commit the spread ran on"),
    "hydrostatic_spread_best_axis": Value(HYDRO_SPREAD, h.spread_max("best", "axis"), "{:.1f} %",
                                          "best: axis maximum below the top layer over the spread"),
    "hydrostatic_spread_best_rms": Value(HYDRO_SPREAD, h.spread_max("best", "rms"), "{:.2f} %",
                                         "best: field rms maximum over the spread"),
    "hydrostatic_drift": Figure(HYDRO_DRIFT, h.drift, "window means every 0.1 s to the end time"),
    "hydrostatic_drift_commit": Value(HYDRO_DRIFT, lambda d: d["metadata"]["commit"][:12], "`{}`",
                                      "commit the drift ran on"),
    "hydrostatic_route_study": Figure(HYDRO_ROUTES, f.accuracy_routes, "the routes through the accuracy-cost study"),
    "hydrostatic_route_study_commit": Value(HYDRO_ROUTES, lambda d: d["commit"][:12], "`{}`",
                                            "commit the routes' study ran on"),
    # README.md
    **{f"readme_best_{k}": Value(HYDRO_SPREAD, h.spread_max("sites_summation", k), fmt,
                                 f"paper_hydrostatic_best (wall sites): {k} maximum over the spread")
       for k, fmt in (("corner", "{:.1f} %"), ("axis", "{:.1f} %"), ("rms", "{:.1f} %"))},
    "readme_vs_pysph": Figure(VS_PYSPH, f.vs_pysph_sentence, "the comparison in one sentence"),
    "readme_vs_pysph_continuity": Figure(VS_PYSPH, f.vs_pysph_ratios("continuity"),
                                         "ratios with density by continuity"),
    # docs/collapse.md, docs/friction.md
    "collapse_series": Figure(COLLAPSES, f.collapse_series, "collapse by aspect ratio, with and without friction"),
    "repose": Figure(REPOSE, f.repose, "angle of repose against mu_f"),
    # docs/collapse.md, lab-scale series (benchmarks/lab_series.py)
    "lab_side_by_side": Figure(LAB, lab.side_by_side, "lab-scale runouts of every variant beside the scalings"),
    "lab_paper": Figure(LAB, lab.variant_table("paper"), "lab-scale series, paper-faithful variant"),
    "lab_friction": Figure(LAB, lab.variant_table("friction"), "lab-scale series, frictional variant"),
    "lab_contact": Figure(LAB, lab.variant_table("contact"), "lab-scale series, contact-physics variant"),
    "lab_targets": Figure(LAB, lab.targets, "issue 12's targets, met or missed"),
    "lab_size_effect": Figure(LAB_SIZE, lab.size_effect, "the contact a = 1 column at L_i = 40 d and 80 d",
                              command=f"python benchmarks/lab_size_effect.py --out {LAB_SIZE}"),
    "lab_profiles": Figure(LAB, lab.profiles, "ensemble-mean final surface profiles"),
    "lab_runs": Figure(LAB, lab.runs, "the runs the lab summary holds"),
    "lab_power_laws": Figure(LAB, lab.power_laws, "power laws fitted to the lab-scale fronts"),
    "lab_misses_contact": Figure(LAB, lab.misses("contact"), "contact variant: missed targets, by how much"),
    "lab_misses_friction": Figure(LAB, lab.misses("friction"), "frictional variant: missed targets, by how much"),
    "lab_misses_paper": Figure(LAB, lab.misses("paper"), "paper variant: missed targets, by how much"),
    # docs/contact.md, "What sets the deposit's shape" (sph_service/contact/sensitivity.py)
    "contact_sensitivity": Figure(CONTACT_SENSITIVITY, cs.table_by_aspect,
                                  "small lab contact column, one ingredient changed at a time",
                                  command=CONTACT_SENSITIVITY_CMD),
    "contact_sensitivity_runs": Figure(CONTACT_SENSITIVITY, cs.run_line, "the sensitivity study's runs",
                                       command=CONTACT_SENSITIVITY_CMD),
    # benchmarks/engine.py results, once stored there (benchmarks/engine.py --out FILE)
    "skin_scan": Figure(SKIN_SCAN, b.skin_scan, "the neighbour list's skin against throughput", command=SKIN_SCAN_CMD),
    "engine_2d": Figure(ENGINE_2D, f.engine_throughput, "2D throughput and memory", command=ENGINE_2D_CMD),
    "engine_2d_summary": Figure(ENGINE_2D, b.engine_summary, "paper column, compile, warm start, spread",
                                command=ENGINE_2D_CMD),
    "engine_ab_restructure": Figure("benchmarks/results/engine_ab_restructure_vs_3ce8d8c.json", b.ab_sentence,
                                    "A/B of the effects restructuring against 3ce8d8c"),
    "engine_ab_vs_3ce8d8c": Figure("benchmarks/results/engine_ab_vs_3ce8d8c.json", b.ab_table,
                                   "A/B of today's engine against 3ce8d8c (issues 14, 15)"),
    "engine_3d": Figure(ENGINE_3D, f.engine_throughput, "3D throughput and memory", command=ENGINE_3D_CMD),
    # README.md, docs/service.md (benchmarks/service.py)
    "service_collapse_table": Figure(SERVICE_COLLAPSE, b.service_overhead_table, "observers' cost on the collapse",
                                     command=SERVICE_COLLAPSE_CMD),
    "service_tank_table": Figure(SERVICE_TANK, b.service_overhead_table, "observers' cost on a 10^5-grain tank",
                                 command=SERVICE_TANK_CMD),
    "service_collapse_overhead": Figure(SERVICE_COLLAPSE, b.service_overhead("collapse"),
                                        "wall overhead, collapse, observed", command=SERVICE_COLLAPSE_CMD),
    "service_tank_overhead": Figure(SERVICE_TANK, b.service_overhead("tank"), "wall overhead, tank, observed",
                                    command=SERVICE_TANK_CMD),
    # README.md, docs/reliability.md (benchmarks/load.py)
    "load_latency": Figure(LOAD, b.load_latency_table, "status-query latency, pool saturated", command=LOAD_CMD),
    "load_p99": Figure(LOAD, b.load_p99, "status-query latency p99", command=LOAD_CMD),
    # README.md, docs/collapse.md (benchmarks/restitution.py)
    "restitution_paper_mu": Figure(RESTITUTION, b.restitution_e("analytic", 0.01),
                                   "e of one contact at the paper's mu, analytic derivative", command=RESTITUTION_CMD),
    "restitution_table": Figure(RESTITUTION, b.restitution_table, "e against mu", command=RESTITUTION_CMD),
    "contact_cost_table": Figure(CONTACT_COST, b.contact_cost_table, "cost ratio per contact effect, resting column",
                                 command=CONTACT_COST_CMD),
    # docs/accuracy.md (benchmarks/cpu_ab.py, stored with the variants it tried)
    "pair_fastmath_ab": Figure(PAIR_FASTMATH_AB, lambda d: b.cpu_ab_table(d["adopted_ab"]),
                               "fast-math flags in the pair passes, CPU-time A/B"),
    # docs/sweeps.md (benchmarks/sweep.py)
    "sweep_benchmark": Figure(SWEEP, b.sweep_table, "sweep speed-up: serial, LocalCluster, plain pool", command=SWEEP_CMD),
    # docs/cosimulation.md (benchmarks/cosim_steps.py)
    "cosim_steps_collapse": Figure(COSIM_STEPS, b.cosim_steps_table("paper_collapse"),
                                   "1 ms vs 20 ms communication steps, paper_collapse", command=COSIM_STEPS_CMD),
    "cosim_steps_rest": Figure(COSIM_STEPS, b.cosim_steps_table("paper_collapse_rest"),
                               "1 ms vs 20 ms communication steps, paper_collapse_rest", command=COSIM_STEPS_CMD),
    "cosim_substeps": Value(COSIM_STEPS, lambda d: d["scenes"]["paper_collapse"]["substeps"],
                            "{0[fine]:,} against {0[coarse]:,}", "CFL sub-steps, 1 ms and 20 ms communication steps",
                            command=COSIM_STEPS_CMD),
}
