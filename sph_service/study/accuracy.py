"""What accuracy costs in time (issue 6): the accuracy-cost study.

    sph-service study accuracy [--quick] [--out DIR] [--only NAME,...]
    python benchmarks/accuracy.py [same options]

Every configuration changes one choice of the baseline -- the paper's column with the
composite kernel (k = 1) and the paper's composite derivative, density summation (10),
mu = 3 (``paper_collapse_rest``), settling relaxation 1/tau = 1000 1/s, c_s = 60 m/s,
C_u = 0.2, float64 -- and is measured on the same work:

1. **Hydrostatic column** (:func:`~sph_service.checks.hydrostatic.hydrostatic_check`,
   its settling criterion and time-averaged pressures): maximum relative pressure error
   in the corner zones and on the axis, rms error over all grains, all against
   rho0 g (y_s - y) with y_s at the top layer's centres; and the free-surface density
   error (top layer's time-averaged density against rho0).
   ``pressure_error`` is the rms of p - rho0 g (y_s - y) over all grains in units of
   the bottom pressure rho0 g H, with y_s half a layer above the top centres: the
   error of the field as a whole, which the near-surface grains (p_ref -> 0) do not
   dominate as they do the relative errors.
2. **Resting column**: from the settled state, relaxation removed, ``drift`` seconds
   more. Energy drift = change of the ``unaccounted`` energy (what the discretisation
   created, MODEL.md) in units of N m |g| d; the final kinetic energy likewise. The
   **cost** is measured on this phase: the best of three timed engine calls over its
   first fifth, each from the same saved state (compilation excluded): wall and CPU
   (this thread) time per simulated second, and particle-steps per second.
3. **Collapse** (column set-up only): ``paper_collapse_rest`` with the same change,
   gate opened after settling; deposit front and final height, relative to the
   configuration ``reference`` (the baseline with C_u = 0.1 and c_s = 600 m/s: the
   same model with the time and compressibility errors made small). The runout error
   is that of the spreading L - L_i; the front is the edge of a grain, so it moves in
   steps of about a grain diameter (one d is 12 % of the paper column's spreading).

Two set-ups: ``column`` is the paper's (mirror side walls, one fixed bottom row, the
gate); ``tank`` is a continuum tank of the same size (mirror side walls and a mirror
floor, ``mirror_walls.floor``) where kernels reaching beyond one grain have their full
support at the boundaries, and where the lattice can be refined (particles per grain
diameter, ``geometry.spacing`` = 1/ppd).

All scenes here have fewer than 4000 grains and run on one thread (Simulation.SERIAL_BELOW).
On a shared machine CPU time is the steadier measure; the table gives both.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..build import build_simulation
from ..checks.hydrostatic import hydrostatic_check
from ..engine import stepper as st
from ..engine.kernels import KERNELS, required_sound_speed
from ..engine.simulation import DivergenceError
from ..runner import run_scene
from ..scene import load_scene

D = 0.016  # grain diameter of the paper's beads [m]
PER_LAYER, LAYERS = 10, 11  # the paper's column


@dataclass(frozen=True)
class Durations:
    """Simulated times [s] of each measurement (hydrostatic check arguments, drift, collapse)."""

    min_settle: float = 0.3
    max_settle: float = 3.0
    window: float = 0.05
    samples: int = 50
    drift: float = 0.5
    gate: float = 0.6
    end: float = 3.6


FULL = Durations()
QUICK = Durations(min_settle=0.1, max_settle=0.4, window=0.02, samples=10, drift=0.05, gate=0.2, end=0.8)
#: for the smoke test only: numbers without meaning, every code path run
TINY = Durations(min_settle=0.01, max_settle=0.03, window=0.005, samples=2, drift=0.005, gate=0.01, end=0.03)


@dataclass(frozen=True)
class Config:
    name: str
    group: str  # which choice it varies
    change: str  # the change from the baseline, in words
    over: dict = field(default_factory=dict)  # scene overrides (dotted keys)
    setup: str = "column"  # "column" (the paper's) or "tank" (continuum tank)
    ppd: int = 1  # particles per grain diameter (tank only)


def density_condition_scale(kind: str, dim: int = 2) -> float:
    """k = h/d at which m W(0) = rho0 with m = rho0 x (volume per grain of the hexagonal
    lattice): h^D = sigma_D f(0) V (the composite kernel meets it at k = 1 by design)."""
    from ..engine.kernels import kernel_f

    cell = math.sqrt(3.0) / 2.0 if dim == 2 else 1.0
    return (kernel_f.py_func(KERNELS[kind], dim, 0.0) * cell) ** (1.0 / dim)


def configurations(quick: bool = False) -> list[Config]:
    """The sweep; ``quick`` keeps the configurations whose structures the tests compile."""
    eq25 = required_sound_speed(LAYERS, D, 9.81)
    cfg = [
        Config("baseline", "baseline", "paper_collapse_rest: composite k=1, composite dW/dr, summation, mu=3"),
        Config("reference", "reference", "C_u=0.1, c_s=600 (numerically converged baseline)",
               {"integrator.courant": 0.1, "material.sound_speed": 600.0}),
        Config("deriv_analytic", "kernel", "composite kernel, analytic dW/dr", {"kernel.derivative": "analytic"}),
    ]
    usual = {"cubic_spline": 1.2, "wendland_c2": 1.3, "lucy": 2.0, "muller": 2.0}
    for kind, k in usual.items():
        k0 = density_condition_scale(kind)
        cfg.append(Config(f"{kind}_k{k:g}", "kernel", f"{kind}, k={k:g} (usual)",
                          {"kernel.kind": kind, "kernel.smoothing_scale": k}))
        cfg.append(Config(f"{kind}_k{k0:.3g}", "kernel", f"{kind}, k={k0:.3g} (m W(0) = rho0)",
                          {"kernel.kind": kind, "kernel.smoothing_scale": round(k0, 4)}))
    cfg += [
        Config("continuity", "density", "continuity, exact pair increments (composite dW/dr)",
               {"integrator.density": "continuity"}),
        Config("continuity_analytic", "density", "continuity, analytic dW/dr",
               {"integrator.density": "continuity", "kernel.derivative": "analytic"}),
        Config("continuity_mu_0.01", "density", "continuity, mu=0.01",
               {"integrator.density": "continuity", "dissipation.mu": 0.01}),
    ]
    cfg += [Config(f"mu_{mu:g}", "dissipation", f"mu={mu:g}", {"dissipation.mu": mu}) for mu in (0.01, 0.1, 0.3, 1.0)]
    cfg += [Config(f"relax_{r:g}", "settling", f"1/tau={r:g} 1/s", {"relaxation.rate": r}) for r in (100.0, 10000.0)]
    cfg.append(Config("relax_none", "settling", "no relaxation (1/tau=1e-3 1/s)", {"relaxation.rate": 1e-3}))
    cfg += [
        Config("cs_eq25", "wave speed", f"c_s={eq25:.1f} (eq. 25 minimum)", {"material.sound_speed": round(eq25, 2)}),
        Config("cs_180", "wave speed", "c_s=180", {"material.sound_speed": 180.0}),
        Config("cs_600", "wave speed", "c_s=600", {"material.sound_speed": 600.0}),
    ]
    cfg += [Config(f"cu_{cu:g}", "time step", f"C_u={cu:g}", {"integrator.courant": cu}) for cu in (0.05, 0.1, 0.3, 0.4)]
    cfg.append(Config("float32", "precision", "float32 storage", {"integrator.precision": "float32"}))
    # the continuum tank: kernels at their usual scales, then particles per grain diameter
    tank = [("composite", 1.0, "composite"), ("composite", 1.0, "analytic")]
    tank += [(kind, k, "analytic") for kind, k in usual.items()]
    for kind, k, deriv in tank:
        cfg.append(Config(f"tank_{kind}" + ("_analytic" if kind == "composite" and deriv == "analytic" else ""),
                          "tank kernel", f"tank, {kind} k={k:g}" + (f", {deriv} dW/dr" if kind == "composite" else ""),
                          {"kernel.kind": kind, "kernel.smoothing_scale": k, "kernel.derivative": deriv}, "tank"))
    cfg.append(Config("tank_wendland_c2_continuity", "tank kernel", "tank, wendland_c2 k=1.3, continuity",
                      {"kernel.kind": "wendland_c2", "kernel.smoothing_scale": 1.3,
                       "integrator.density": "continuity"}, "tank"))  # fmt: skip
    for kind, k, ppds in (("wendland_c2", 1.3, (2, 3)), ("cubic_spline", 1.2, (2,))):
        for ppd in ppds:
            cfg.append(Config(f"tank_{kind}_ppd{ppd}", "resolution", f"tank, {kind} k={k:g}, {ppd} particles per d",
                              {"kernel.kind": kind, "kernel.smoothing_scale": k}, "tank", ppd))
    if quick:
        keep = ("baseline", "reference", "deriv_analytic", "continuity", "mu_0.01", "cu_0.4")
        cfg = [c for c in cfg if c.name in keep]
    return cfg


# --------------------------------------------------------------------------- scenes
def hydrostatic_scene(cfg: Config, dur: Durations):
    """The column between its walls (the gate closed, no channel beyond it), or the tank."""
    over = dict(cfg.over)
    if cfg.setup == "tank":
        base = "paper_hydrostatic"
        n, layers, s = PER_LAYER * cfg.ppd, LAYERS * cfg.ppd, 1.0 / cfg.ppd
        over = {"effects": ["gravity", "pressure", "dissipation", "mirror_walls", "relaxation"],
                "bottom_particles": None, "mirror_walls.floor": True, "dissipation.mu": 3.0,
                "geometry.per_layer": n, "geometry.layers": layers, "geometry.spacing": s, **over}  # fmt: skip
    else:
        base = "paper_collapse_rest"
        width = (PER_LAYER + 0.5) * D
        over = {"geometry.channel_length": width, "geometry.gate_position": width, **over}
    over["end_time"] = dur.max_settle + dur.window + dur.drift + 1.0
    return load_scene(base, over)


def collapse_scene(cfg: Config, dur: Durations):
    return load_scene("paper_collapse_rest", {"gate.open_time": dur.gate, "end_time": dur.end, **cfg.over})


# --------------------------------------------------------------------------- measuring
def _clock():
    return time.perf_counter(), time.thread_time()


def measure(cfg: Config, dur: Durations) -> dict:
    """One configuration's errors and costs (module docstring). Never raises for a run
    that diverges: ``status`` names the phase that failed, ``reason`` says why."""
    row: dict = {"name": cfg.name, "group": cfg.group, "change": cfg.change, "setup": cfg.setup, "ppd": cfg.ppd,
                 "status": "ok", "load_average": os.getloadavg()[0]}  # fmt: skip
    w_all, c_all = _clock()
    scene = hydrostatic_scene(cfg, dur)
    sim = build_simulation(scene)
    row["n_particles"] = sim.n
    phase = "hydrostatic"
    try:
        sim.initialise()  # numba compiles (or loads) here, outside every timing
        w0, c0 = _clock()
        try:
            rep = hydrostatic_check(scene, sim=sim, min_settle=dur.min_settle, max_settle=dur.max_settle,
                                    window=dur.window, samples=dur.samples)  # fmt: skip
        finally:
            # a fallback cost, for a column that diverges before the resting phase
            w1, c1 = _clock()
            row.update(cost_phase="hydrostatic check", wall_per_sim_s=(w1 - w0) / max(sim.time, 1e-12),
                       cpu_per_sim_s=(c1 - c0) / max(sim.time, 1e-12),
                       particle_steps_per_s=sim.n * sim.step / max(w1 - w0, 1e-12))  # fmt: skip
        row.update(hydrostatic_errors(rep))
        phase = "resting"
        row.update(resting_column(sim, dur))
    except DivergenceError as exc:
        row["status"] = f"diverged: {phase}"
        row["reason"] = str(exc)
    if cfg.setup == "column":
        res = run_scene(collapse_scene(cfg, dur))
        m = res.metrics
        row.update(
            collapse_status=res.status if res.status == "done" else f"{res.status}: {res.reason}",
            came_to_rest=m["came_to_rest"], time_to_rest=m["time_to_rest"], runout_front=m["runout_front"],
            initial_runout=m["initial_runout"], final_height=m["final_height"], collapse_steps=m["steps"],
            collapse_wall_s=m["wall_time_s"],
        )  # fmt: skip
    w1, c1 = _clock()
    row["total_wall_s"], row["total_cpu_s"] = w1 - w_all, c1 - c_all
    return row


def hydrostatic_errors(rep: dict) -> dict:
    """The check's relative errors (free surface at the top layer's centres), and the
    pressure error of the whole field in units of the bottom pressure rho0 g H (free
    surface half a layer above the top centres, where a grain's own weight puts it)."""
    surf = rep["surfaces"]["top_centres"]
    half = rep["surfaces"]["half_layer_above"]
    y = np.asarray(rep["grains"]["y"])
    p = np.asarray(rep["grains"]["p_mean"])
    rho_g = rep["rho0"] * rep["g"]
    depth = half["y_s"] - y
    return dict(
        stationary=rep["stationary"], settled_at=rep["settled_at"],
        corner_error=surf["corner_max_rel_error"], axis_error=surf["axis_max_rel_error"],
        rms_error=surf["rms_rel_error"], rms_error_half_layer=half["rms_rel_error"],
        pressure_error=float(np.sqrt(np.mean((p - rho_g * depth) ** 2)) / (rho_g * depth.max())),
        surface_density_error=rep["free_surface_density"]["top_layer_mean_rel_error"],
    )  # fmt: skip


def resting_column(sim, dur: Durations, repeats: int = 3) -> dict:
    """From the settled column, relaxation removed: the energy the discretisation creates
    over ``dur.drift`` (units N m |g| d) and the final kinetic energy; and the cost, the
    best of ``repeats`` timed runs of the first ``dur.drift / 5`` from the same state."""
    sim.params[st.P_RELAX_UNTIL] = -1.0
    scale = sim.n * float(sim.params[st.P_MASS]) * 9.81 * sim.meta.grain_diameter
    state = io.BytesIO()
    sim.save(state)
    t0, s0 = sim.time, sim.step
    window = dur.drift / 5
    best = None
    for _ in range(repeats):
        state.seek(0)
        sim.restore(state)
        w0, c0 = _clock()
        sim.advance_to(t0 + window)
        w1, c1 = _clock()
        if best is None or c1 - c0 < best[1]:
            best = (w1 - w0, c1 - c0)
    steps = sim.step - s0
    state.seek(0)
    sim.restore(state)
    e0 = sim.energy()
    sim.advance_to(t0 + dur.drift)
    e1 = sim.energy()
    wall, cpu = best
    return dict(
        energy_drift=(e1["unaccounted"] - e0["unaccounted"]) / scale, kinetic_end=e1["kinetic"] / scale,
        cost_phase="resting column", steps_per_sim_s=steps / window, wall_per_sim_s=wall / window,
        cpu_per_sim_s=cpu / window, particle_steps_per_s=sim.n * steps / wall, particle_steps_per_cpu_s=sim.n * steps / cpu,
    )  # fmt: skip


def add_collapse_errors(rows: list[dict]) -> str:
    """Runout (spreading) and final-height errors against ``reference`` (else ``baseline``)."""
    by = {r["name"]: r for r in rows}
    ref = by.get("reference") or by.get("baseline")
    ok = ref is not None and ref.get("collapse_status") == "done"
    for r in rows:
        if not ok or r.get("collapse_status") != "done":
            continue
        spread_ref = ref["runout_front"] - ref["initial_runout"]
        r["runout_error"] = abs((r["runout_front"] - r["initial_runout"]) - spread_ref) / spread_ref
        r["height_error"] = abs(r["final_height"] - ref["final_height"]) / ref["final_height"]
    return ref["name"] if ok else ""


# --------------------------------------------------------------------------- analysis
def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (cost, error) that no other point beats in both, by cost."""
    idx = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in idx:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def cost_per_digit(rows, error_key, cost_key="cpu_per_sim_s") -> dict | None:
    """Along the Pareto front of (cost, error): the cost factor for a tenfold smaller
    error, from a least-squares line log10(cost) = a - b log10(error) (b = digits of cost
    per digit of accuracy), and the front itself."""
    pts = [(r[cost_key], r[error_key], r["name"]) for r in rows if _finite(r.get(cost_key)) and _finite(r.get(error_key))
           and r[error_key] > 0]  # fmt: skip
    if len(pts) < 2:
        return None
    front = [pts[i] for i in pareto_front([(c, e) for c, e, _ in pts])]
    out = {"front": [{"name": n, "cost": c, "error": e} for c, e, n in front]}
    if len(front) >= 2:
        lc = np.log10([c for c, _, _ in front])
        le = np.log10([e for _, e, _ in front])
        slope = np.polyfit(-le, lc, 1)[0] if np.ptp(le) > 0 else float("nan")
        out["cost_factor_per_digit"] = float(10**slope)
    return out


def _finite(v) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


# --------------------------------------------------------------------------- output
COLUMNS = [
    ("name", "config", "{}"), ("status", "status", "{}"), ("n_particles", "N", "{}"),
    ("pressure_error", "p error [rho0 g H] %", "pct"), ("corner_error", "corner %", "pct"),
    ("axis_error", "axis %", "pct"), ("rms_error", "rms %", "pct"), ("surface_density_error", "surface rho %", "pct"),
    ("energy_drift", "drift [N m g d]", "{:+.2g}"), ("runout_error", "runout %", "pct"),
    ("height_error", "height %", "pct"), ("came_to_rest", "rest", "{}"),
    ("cpu_per_sim_s", "CPU s / sim s", "{:.3g}"), ("wall_per_sim_s", "wall s / sim s", "{:.3g}"),
    ("particle_steps_per_cpu_s", "M part-steps / CPU s", "M"),
]  # fmt: skip
#: the errors the Pareto analysis uses, with their titles
ERRORS = {
    "pressure_error": "hydrostatic pressure error, rms in units of rho0 g H",
    "corner_error": "hydrostatic corner error (max relative)",
    "height_error": "collapse final-height error vs the reference",
    "runout_error": "collapse runout (spreading) error vs the reference",
}


def _fmt(v, f):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if f == "pct":
        return f"{100 * v:.3g}"
    if f == "M":
        return f"{v / 1e6:.2f}"
    return f.format(v)


def markdown_table(rows) -> str:
    head = "| " + " | ".join(t for _, t, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = [_fmt(r.get(k), f) for k, _, f in COLUMNS]
        if r.get("collapse_status", "done") != "done":
            cells[[k for k, _, _ in COLUMNS].index("came_to_rest")] = "diverged"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_pareto(rows, path, ref_name: str):
    """Error against cost, one panel per entry of ERRORS, with the Pareto front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({r["group"] for r in rows})
    colours = {g: plt.cm.tab20(i / max(len(groups) - 1, 1)) for i, g in enumerate(groups)}
    fig, axes = plt.subplots(2, 2, figsize=(13, 10), dpi=100)
    for ax, (key, title) in zip(axes.ravel(), ERRORS.items()):
        pts = [r for r in rows if _finite(r.get("cpu_per_sim_s"))]
        if key in ("height_error", "runout_error"):
            pts = [r for r in pts if r["setup"] == "column"]
        shown = [r for r in pts if _finite(r.get(key)) and r[key] > 0]
        for r in shown:
            ax.scatter(r["cpu_per_sim_s"], r[key], color=colours[r["group"]], s=30, zorder=3)
            ax.annotate(r["name"], (r["cpu_per_sim_s"], r[key]), fontsize=6, xytext=(3, 2), textcoords="offset points")
        exact = [r for r in pts if r.get(key) == 0.0]  # the collapse reference itself
        bottom = min([r[key] for r in shown], default=1e-3) / 1.5
        for r in exact:
            ax.scatter(r["cpu_per_sim_s"], bottom, marker="*", color=colours[r["group"]], s=60)
            ax.annotate(r["name"] + " (= 0)", (r["cpu_per_sim_s"], bottom), fontsize=6, xytext=(3, 2),
                        textcoords="offset points")  # fmt: skip
        failed = [r for r in pts if r not in shown and r not in exact]
        top = max([r[key] for r in shown], default=1.0) * 1.5
        for r in failed:
            ax.scatter(r["cpu_per_sim_s"], top, marker="x", color=colours[r["group"]], s=30)
            ax.annotate(r["name"], (r["cpu_per_sim_s"], top), fontsize=6, rotation=60, xytext=(2, 3),
                        textcoords="offset points")  # fmt: skip
        cd = cost_per_digit(shown, key)
        if cd and len(cd["front"]) > 1:
            fx = [p["cost"] for p in cd["front"]]
            fy = [p["error"] for p in cd["front"]]
            ax.step(fx, fy, where="post", color="k", lw=1, zorder=2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("cost: CPU seconds per simulated second (one core)")
        ax.set_ylabel("relative error")
        ax.set_title(title + ("\n(x: diverged, drawn at the top; line: Pareto front)" if failed else
                              "\n(line: Pareto front)"), fontsize=9)  # fmt: skip
        ax.grid(True, which="both", alpha=0.3)
    handles = [plt.Line2D([], [], marker="o", ls="", color=colours[g], label=g) for g in groups]
    fig.legend(handles=handles, fontsize=8, loc="lower center", ncol=min(len(groups), 6))
    fig.suptitle(f"sph-service: accuracy against cost (collapse reference: {ref_name})", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path)
    plt.close(fig)


def run_study(configs, dur: Durations, out_dir, progress=print) -> dict:
    """Measure ``configs``; write accuracy.json, accuracy.csv, accuracy_table.md and
    accuracy_pareto.png to ``out_dir``; return the JSON document."""
    import numba

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t_start = time.perf_counter()
    for i, cfg in enumerate(configs):
        row = measure(cfg, dur)
        rows.append(row)
        if progress:
            progress(f"[{i + 1}/{len(configs)}] {cfg.name}: {row['status']}, rms {_fmt(row.get('rms_error'), 'pct')} %, "
                     f"{row['total_wall_s']:.1f} s wall")  # fmt: skip
    ref = add_collapse_errors(rows)
    doc = {
        "load_average_end": os.getloadavg(),
        "durations": asdict(dur),
        "collapse_reference": ref,
        "machine": {"cpus": os.cpu_count(), "numba": numba.__version__, "threads_used": 1},
        "sweep_wall_s": time.perf_counter() - t_start,
        "cost_per_digit": {k: cost_per_digit(rows, k) for k in ERRORS},
        "rows": rows,
    }
    write_outputs(doc, out)
    return doc


def write_outputs(doc: dict, out: Path) -> None:
    """accuracy.json, accuracy.csv, accuracy_table.md and accuracy_pareto.png from ``doc``."""
    rows = doc["rows"]
    (out / "accuracy.json").write_text(json.dumps(doc, indent=1, default=float))
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "accuracy.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    (out / "accuracy_table.md").write_text(markdown_table(rows) + "\n")
    plot_pareto(rows, out / "accuracy_pareto.png", doc["collapse_reference"])


def main(args) -> int:
    """Entry point of ``sph-service study accuracy`` and ``benchmarks/accuracy.py``."""
    if args.replot:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_outputs(json.loads(Path(args.replot).read_text()), out)
        return 0
    dur = QUICK if args.quick else FULL
    configs = configurations(args.quick)
    if args.only:
        names = args.only.split(",")
        configs = [c for c in configurations(False) if c.name in names]
        missing = set(names) - {c.name for c in configs}
        if missing:
            print(f"error: unknown configurations {sorted(missing)}")
            return 2
    if args.tiny:
        dur = TINY
    doc = run_study(configs, dur, args.out)
    print(f"wrote {args.out}/accuracy.json, accuracy.csv, accuracy_table.md, accuracy_pareto.png "
          f"({doc['sweep_wall_s']:.0f} s)")  # fmt: skip
    return 0


def add_arguments(p):
    p.add_argument("--quick", action="store_true", help="six configurations, short runs (a few minutes)")
    p.add_argument("--out", default="runs/accuracy", help="output folder (default: runs/accuracy)")
    p.add_argument("--only", help="comma-separated configuration names, from the full list")
    p.add_argument("--tiny", action="store_true", help="smoke test: meaningless durations, every code path")
    p.add_argument("--replot", metavar="JSON", help="rewrite the table and plot of an earlier accuracy.json into --out")

