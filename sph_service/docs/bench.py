"""Renderers of the benchmarks' stored results (benchmarks/results/*.json, each written
by ``benchmarks/<name>.py --out FILE`` with its run metadata): the service's overhead,
status-query latency, restitution, the engine's speed summary.

Each takes the parsed JSON and returns markdown; a result's own load average and date
are part of what a figure states (the machine is shared: a figure without its load
cannot be compared).
"""

from __future__ import annotations

from .tables import DASH, table


def _when(doc) -> str:
    """'2026-12-17, load 1.2 -> 1.9' from a result's metadata (run_metadata / finish_metadata)."""
    m = doc.get("metadata", {})
    date = str(m.get("started", m.get("date", "")))[:10]
    lo, hi = m.get("load_average_start"), m.get("load_average_end")
    load = f"load {lo[0]:.1f} -> {hi[0]:.1f}" if lo and hi else ""
    return ", ".join(s for s in (date, load) if s)


def signed_pct(x: float) -> str:
    return f"{100 * x:+.1f} %"


# ----------------------------------------------------------------- benchmarks/service.py
#: the variants benchmarks/service.py measures against ``bare``, in the table's order
SERVICE_VARIANTS = (("observed", "observed (recorders + publisher)"), ("recorders", "recorders only"),
                    ("publisher", "publisher only"), ("observed_inline", "recorders on the engine thread"))  # fmt: skip


def _case(doc, name: str) -> dict:
    for c in doc["cases"]:
        if c["case"] == name:
            return c
    raise KeyError(f"no case {name!r} in the result (cases: {[c['case'] for c in doc['cases']]})")


def service_overhead_table(doc) -> str:
    """benchmarks/service.py: per case, the bare run and each observed variant: best
    wall time of N, overhead of the best and of the median wall time, CPU overhead,
    and the engine thread's time per frame handing frames over."""
    rows = []
    for c in doc["cases"]:
        bare = min(c["wall_s"]["bare"])
        n = len(c["wall_s"]["bare"])
        rows.append([f"`{c['scene']}` ({c['case']})", f"{c['n_particles']:,}", f"{c['steps']:,} / {c['frames']}",
                     f"bare, best of {n}", f"{bare:.3f} s", DASH, DASH, DASH])  # fmt: skip
        for key, title in SERVICE_VARIANTS:
            if key not in c:
                continue
            v = c[key]
            rows.append(["", "", "", title, f"{min(c['wall_s'][key]):.3f} s",
                         f"**{signed_pct(v['overhead_wall'])}** / {signed_pct(v['overhead_wall_median'])}",
                         signed_pct(v["overhead_cpu"]), f"{v['engine_thread_ms_per_frame']:.2f} ms"])  # fmt: skip
    head = ["case", "grains", "steps / frames", "variant", "wall", "overhead wall, best / median", "overhead CPU",
            "engine thread per frame"]  # fmt: skip
    return table(head, rows) + f"\n\n({_when(doc)})"


def service_overhead(case: str, variant: str = "observed"):
    """The wall-time overhead of ``variant`` over bare (best of N) for ``case``, as '+2.9 %'."""
    return lambda doc: signed_pct(_case(doc, case)[variant]["overhead_wall"])


# ----------------------------------------------------------------- benchmarks/load.py
def load_latency_table(doc) -> str:
    """benchmarks/load.py: status-query latency with the pool saturated."""
    lat = doc["status_latency_ms"]
    m = doc.get("metadata", {})
    lo = m.get("load_average_start", [doc.get("machine", {}).get("load_avg_1min", float("nan"))])[0]
    sat = "saturated" if doc.get("saturated") else "NOT saturated at the end"
    row = [f"{lat['n']:,} queries, {doc['workers']} workers, {doc['runs_submitted']} runs ({sat}), load {lo:.1f}",
           f"{lat['median']:.2f} ms", f"{lat['p90']:.1f} ms", f"{lat['p99']:.1f} ms", f"{lat['max']:.0f} ms"]
    return table(["status-query latency", "median", "p90", "p99", "max"], [row]) + f"\n\n({_when(doc)})"


def load_p99(doc) -> str:
    return f"{doc['status_latency_ms']['p99']:.0f} ms"


# ----------------------------------------------------------------- benchmarks/restitution.py
def restitution_e(derivative: str, mu: float):
    """e of the first bounce for (derivative, mu), at the lowest drop height stored."""

    def get(doc) -> str:
        rows = [r for r in doc["rows"] if r.get("derivative") == derivative and r["mu"] == mu]
        if not rows:
            raise KeyError(f"no restitution row for derivative {derivative!r}, mu = {mu}")
        return f"{min(rows, key=lambda r: r['drop_height'])['e_first']:.3f}"

    return get


def restitution_table(doc) -> str:
    """e (first bounce) against mu, one row per derivative, at the lowest drop height;
    the spread over the drop heights beside it."""
    derivs = list(dict.fromkeys(r["derivative"] for r in doc["rows"]))
    mus = sorted({r["mu"] for r in doc["rows"]})
    rows = []
    for d in derivs:
        cells, spread = [f"e, {d} derivative"], 0.0
        for mu in mus:
            rs = [r for r in doc["rows"] if r["derivative"] == d and r["mu"] == mu]
            if not rs:
                cells.append(DASH)
                continue
            es = [r["e_first"] for r in rs]
            spread = max(spread, (max(es) - min(es)) / max(es) if max(es) > 0 else 0.0)
            cells.append(f"{min(rs, key=lambda r: r['drop_height'])['e_first']:.3f}")
        rows.append(cells + [f"{100 * spread:.1f} %"])
    return table(["mu", *(f"{m:g}" for m in mus), "spread over drop heights"], rows) + f"\n\n({_when(doc)})"


def contact_cost_table(doc) -> str:
    """benchmarks/contact_cost.py: time per grain-step of the resting column with each
    contact effect added, against the column without them (CPU and wall ratios)."""
    base = doc["variants"]["base"]
    rows = [["none (the column's own effects)", f"{base['cpu_us_per_grain_step']:.3f}", "1", "1"]]
    for name, v in doc["variants"].items():
        if name == "base":
            continue
        rows.append([name, f"{v['cpu_us_per_grain_step']:.3f}", f"{v['ratio_cpu']:.1f}", f"{v['ratio_wall']:.1f}"])
    contact = ", ".join(f"{k} {v:g}" for k, v in doc["contact"].items())
    head = ["contact effects added", "CPU us per grain-step", "CPU ratio", "wall ratio"]
    return table(head, rows) + (f"\n\n({doc['scene']}, {base['grains']} grains, {doc['derivative']} derivative, "
                                f"{doc['threads']} numba thread; [contact] {contact}; {_when(doc)})")


# ----------------------------------------------------------------- benchmarks/engine.py
def engine_summary(doc) -> str:
    """benchmarks/engine.py (2D): the paper's column, compile and warm start, and the
    spread of the time per particle-step from 10^4 grains up."""
    rows = []
    col = doc.get("paper_column")
    if col:
        rows.append([f"paper column (`{col['scene']}`, {col['steps']:,} steps)", f"{col['wall_s']:.2f} s wall"])
    jit = doc.get("jit", {})
    for label, what in (("cold", "cold compile (new process to first step)"),
                        ("warm", "warm start from the numba cache (new process to first step)")):  # fmt: skip
        j = jit.get(label)
        if j:
            rows.append([what, "failed" if "error" in j else f"{j['process_wall_s']:.2f} s"])
    for k in sorted(doc):
        if k.startswith("ns_per_particle_step_spread_1e4_up_threads_"):
            rows.append([f"time per particle-step, spread from 10^4 grains up, {k.rsplit('_', 1)[1]} thread(s)",
                         f"{doc[k]:.2f}x"])
    if "peak_rss_mb" in doc:
        rows.append(["peak memory of the run", f"{doc['peak_rss_mb']:.0f} MB"])
    return table(["", "measured"], rows) + f"\n\n({_when(doc)})"


# ----------------------------------------------------------------- benchmarks/cosim_steps.py
def _sig(x: float) -> str:
    return f"{x:.2g}" if x >= 1e-3 or x == 0.0 else f"{x:.0e}".replace("e-0", "e-")


def cosim_steps_table(scene: str):
    """benchmarks/cosim_steps.py: per window, the largest difference of each output
    between 1 ms and 20 ms communication steps; last row, 20 ms against 20 ms with one
    grain moved before the gate opens, over the last window."""

    def render(doc) -> str:
        e = doc["scenes"][scene]
        cols = ("kinetic_energy", "runout", "height", "com_x", "com_y")
        p = doc["protocol"]
        fine, coarse = f"{1e3 * p['fine_s']:g} ms", f"{1e3 * p['coarse_s']:g} ms"
        rows = []
        for w in e["fine_vs_coarse"]:
            lo, hi = w["window_s"]
            label = f"{lo:g} - {hi:g}" + (" (settling)" if hi <= p["settle_s"] else "")
            rows.append([label] + [_sig(w[c]) for c in cols])
        last = e["coarse_vs_moved"][-1]
        lo, hi = last["window_s"]
        rows.append([f"{coarse} vs {coarse} with one grain moved {p['perturbation_m']:g} m, {lo:g} - {hi:g}"]
                    + [_sig(last[c]) for c in cols])
        head = [f"window [s] ({fine} vs {coarse})", "KE / N m g d", "runout / d", "height / d", "com_x / d",
                "com_y / d"]  # fmt: skip
        return table(head, rows)

    return render


# ----------------------------------------------------------------- benchmarks/engine.py --compare-ref
def ab_sentence(doc) -> str:
    """An A/B (engine.py --compare-ref): the range of the new/ref ratios of time per
    particle-step, one 10^4-grain figure, and the paper column's ratio."""
    r = doc["ratio_new_over_ref"]
    per_step = [v for k, v in r.items() if k.endswith("ns_per_particle_step")]
    k = "throughput.10000.threads_1.ns_per_particle_step"
    new, ref = doc["best"]["new"][k], doc["best"]["ref"][k]
    return (f"{min(per_step):.1f}-{max(per_step):.1f}x more time per particle-step (10^4 grains, one thread: "
            f"{new:.0f} vs {ref:.0f} ns) and {r['paper_column.wall_s']:.1f}x for the paper's column")


def ab_table(doc) -> str:
    """An A/B (engine.py --compare-ref): per N and thread count, each side's best time per
    particle-step and new / ref, then the paper column's wall time; the commits and when."""
    best, r = doc["best"], doc["ratio_new_over_ref"]
    rows = []
    for k in sorted((k for k in r if k.startswith("throughput.")), key=lambda k: (int(k.split(".")[1]), k)):
        _, n, threads, _ = k.split(".")
        rows.append([f"{int(n):,}", threads[8:], f"{best['ref'][k]:.0f} ns", f"{best['new'][k]:.0f} ns", f"{r[k]:.2f}"])
    k = "paper_column.wall_s"
    if k in r:
        rows.append(["paper column", DASH, f"{best['ref'][k]:.3f} s", f"{best['new'][k]:.3f} s", f"{r[k]:.2f}"])
    new = str(doc.get("metadata", {}).get("commit", ""))[:7]
    head = ["grains", "threads", f"ref ({doc['reference']})", f"new ({new})", "new / ref"]
    return table(head, rows) + f"\n\nBest of {doc['rounds']} alternating rounds per side ({_when(doc)})."


# ----------------------------------------------------------------- benchmarks/cpu_ab.py
#: cpu_ab.py's scenes, as the tables name them (their builders: cpu_ab.py's docstring)
CPU_AB_SCENES = {"continuity": "vs_pysph tank, density by continuity (5,022 grains, Wendland C2)",
                 "summation": "vs_pysph tank, summation", "tank": "composite kernel, 10^4-grain tank at rest",
                 "flow": "composite kernel, 10^4-grain frictional flow"}


def cpu_ab_table(runs) -> str:
    """cpu_ab.py A/Bs (a dict of its outputs, each a scene set): per scene, each side's best CPU
    ns per particle-step over its rounds and new / ref; the commits, rounds and when."""
    rows, notes = [], []
    for doc in runs.values():
        for scene, ratio in doc["new_over_ref"].items():
            rows.append([CPU_AB_SCENES.get(scene, scene), f"{doc['best']['ref'][scene]:.1f}",
                         f"{doc['best']['new'][scene]:.1f}", f"{ratio:.3f}"])
        m = doc.get("metadata", {})
        rounds = len(doc["runs"]["new"])
        notes.append(f"{str(m.get('commit', ''))[:7]} against {doc['ref']}, {rounds} rounds, {_when(doc)}")
    head = ["scene (1 thread, CPU ns per particle-step, best of each side's rounds)", "ref", "new", "new / ref"]
    return table(head, rows) + f"\n\n({'; '.join(notes)})"


# ------------------------------------------------------- benchmarks/engine.py --skin-scan
def skin_scan(doc) -> str:
    """The neighbour list's skin against throughput on the collapsing column."""
    scan = doc["skin_scan"]
    skins = sorted(scan, key=float)
    threads = sorted({k for s in skins for k in scan[s] if k.startswith("threads_")}, key=lambda k: int(k[8:]))
    rows = [[f"{float(s):g} d", f"{scan[s][threads[0]]['list_rebuilds_per_step']:.3f}"]
            + [f"{scan[s][t]['particle_steps_per_s'] / 1e6:.2f}" for t in threads] for s in skins]
    n = scan[skins[0]]["n"]
    head = ["skin", "list rebuilds per step"] + [f"M particle-steps/s, {t[8:]} thread{'s' if t[8:] != '1' else ''}"
                                                 for t in threads]  # fmt: skip
    return table(head, rows) + f"\n\n{n} grains of the collapsing column ({_when(doc)})."


# ----------------------------------------------------------------- benchmarks/sweep.py
def sweep_table(doc) -> str:
    """The sweep benchmark: speed-up of a 2-worker LocalCluster over serial, beside a plain
    process pool of as many processes (what the machine gives two processes at all)."""
    rounds = doc["per_round"]

    def med(key):
        vals = sorted(r[key] for r in rounds if key in r)
        return vals[len(vals) // 2] if vals else None

    def rng(key, form):
        vals = [r[key] for r in rounds if key in r]
        return f"{form.format(min(vals))}-{form.format(max(vals))}" if vals else DASH

    def f(x, form):
        return DASH if x is None else form.format(x)

    lo, hi = doc.get("load_average_start"), doc.get("load_average_end")
    rows = [
        ["serial, one process", f(med("serial_wall_s"), "{:.2f}"), "1", DASH],
        [f"Dask LocalCluster, {doc['workers']} workers", f(med("sweep_wall_s"), "{:.2f}"),
         f"**{doc['speed_up']:.2f}** ({rng('speed_up', '{:.2f}')})", f"{doc['overhead_per_case_s']:.2f}"],
        [f"plain process pool, {doc['workers']} processes", f(med("plain_wall_s"), "{:.2f}"),
         f"{f(doc.get('plain_speed_up'), '{:.2f}')} ({rng('plain_speed_up', '{:.2f}')})", DASH],
    ]  # fmt: skip
    head = ["runner", "wall, median [s]", "speed-up, median (min-max)", "overhead per case [s]"]
    eff = doc.get("dask_efficiency")
    note = (f"\n\n{doc['cases']} cases of `{doc['scene']}`, {doc['rounds']} rounds after {doc['warmup_rounds']} "
            f"uncounted; commit `{doc['commit'][:7]}`{' (dirty)' if doc.get('dirty') else ''}, "
            f"{str(doc.get('started', ''))[:10]}, load {lo[0]:.1f} -> {hi[0]:.1f}"
            + (f"; Dask's efficiency against the plain pool {eff:.2f}" if eff is not None else "") + ".")  # fmt: skip
    return table(head, rows) + note
