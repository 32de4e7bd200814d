"""Renderers of the lab-scale collapse series (docs/collapse/lab_series.json, written by
benchmarks/lab_series.py through sph_service.study.lab_series): the side-by-side runout
table, one detail table per variant, the targets, the profiles and the runs.

Ensemble cells are ``mean ± sd`` (sample standard deviation over the seeds, ddof = 1)
with the seed count; only the JSON is read.

Where a comparison lies outside the range the family states its fit for (the rods'
runout fit holds for 0.65 < a, arXiv:1512.05180; ``scaling.rods_in_range``), the tables
say so, show the value as an extrapolation that is not a target, and give what the
family states there instead (H_inf/H_i = 1, ``targets.height_vs_rods``).
"""

from __future__ import annotations

from .tables import DASH, fmt, table

VARIANTS = ("paper", "friction", "contact")
TITLES = {"paper": "paper-faithful", "friction": "frictional (regularised Coulomb)",
          "contact": "contact physics (rotation, tangential spring, rolling resistance, restitution)"}  # fmt: skip


def _pm(s: dict, f: str = "{:.2f}") -> str:
    if not s or s.get("mean") is None:
        return DASH
    if s.get("n", 0) <= 1:
        return f.format(s["mean"]) + " (1 seed)"
    return f"{f.format(s['mean'])} ± {f.format(s['std'])}"


def _farthest(g: dict) -> str:
    """The farthest grain's runout, marked where a seed's grain reached the far wall (within 0.1 L_i)."""
    s = g["normalised_runout_farthest"]
    wall = g.get("far_wall")
    at_wall = wall is not None and s.get("max") is not None and s["max"] >= wall - 0.1  # 4 d at L_i = 40.5 d
    return _pm(s) + (" (far wall)" if at_wall else "")


def _groups(doc) -> dict:
    """{a_nominal: {variant: group}}."""
    out: dict = {}
    for v, gs in doc["aggregates"].items():
        for g in gs:
            out.setdefault(g["a_nominal"], {})[v] = g
    return dict(sorted(out.items()))


def side_by_side(doc) -> str:
    """Deposit-front runout (L_inf - L_i)/L_i of every variant beside the scalings, by a."""
    variants = [v for v in VARIANTS if v in doc["aggregates"]]
    rows = []
    for a_nom, by in _groups(doc).items():
        g0 = next(iter(by.values()))
        sc = g0["scaling"]
        band = (f"{sc['band_low']:.2f}-{sc['band_high']:.2f}" if sc["band_high"] != sc["band_low"]
                else f"{sc['lube']:.2f}")  # fmt: skip
        cells = [f"{a_nom:g} ({g0['a_mean']:.3f})", _rods_cell(sc), band]
        for v in variants:
            g = by.get(v)
            cells.append(DASH if g is None else f"{_pm(g['normalised_runout_front'])} / {_farthest(g)}")
        rows.append(cells)
    head = ["a (built)", "true 2D rods", "quasi-2D beads (Lube; band to 1.8 a)"]
    head += [f"{TITLES[v]}: front / farthest" for v in variants]
    return table(head, rows)


def variant_table(variant: str):
    """Every measured quantity of one variant, by a (mean ± sd over the seeds)."""

    def render(doc) -> str:
        gs = doc["aggregates"].get(variant)
        if not gs:
            return f"(the `{variant}` variant has not been run yet)"
        rows = []
        for g in gs:
            rest = f"{g['n_rest']}/{g['n_done']}"
            if g["n_rest"]:
                rest += f": {_pm(g['time_to_rest_after_gate_tau'], '{:.1f}')}"
            fr = g["targets"]["front_vs_rods"]
            failed = "; ".join(f"seed {x['seed']}: {_why(x)}" for x in g["failed"])
            rows.append([
                f"{g['a_mean']:.3f}", f"{g['n_done']}/{g['n']}" + (f" ({failed})" if failed else ""),
                _pm(g["normalised_runout_front"]),
                f"{g['normalised_runout_front']['min']:.2f}-{g['normalised_runout_front']['max']:.2f}"
                if g["normalised_runout_front"]["mean"] is not None else DASH,
                _farthest(g), fmt(fr["deviation"], "{:+.0%}") + ("" if _in_range(fr) else " (extrapolated)"),
                _pm(g["final_height_over_H_i"]), _pm(g["wall_height_over_H_i"]),
                fmt(g["scaling"].get("rods_height_reference"), "{:.2f}"), _pm(g["final_height_over_L_i"]), rest,
                _pm(g["repose_deg"], "{:.1f}"), _pm(g["case_wall_s"], "{:.0f}"),
                f"{g['load_average_start']['mean']:.1f}-{g['load_average']['mean']:.1f}"
                if g["load_average"]["mean"] is not None else DASH,
            ])  # fmt: skip
        return table(["a", "runs done", "front (L-L_i)/L_i", "front min-max", "farthest (L-L_i)/L_i",
                      "front vs rods", "H_inf/H_i (highest top)", "height at the wall / H_i",
                      "rods' H_inf/H_i (reference)", "H_inf/L_i",
                      "at rest: runs, t after gate [tau]",
                      "repose [deg]", "wall per case [s]", "load start-end"], rows)

    return render


def _why(failed: dict) -> str:
    """``failed, t = 1.49 s: grain left the domain`` from a divergence's reason."""
    reason = failed.get("reason") or ""
    t = reason.split("t = ", 1)[1].split(",", 1)[0] if "t = " in reason else None
    what = reason.rsplit(": ", 1)[-1] if ": " in reason else reason
    return f"{failed['status']}" + (f" at t = {t}" if t else "") + (f": {what}" if what else "")


def _mark(met: bool, text: str) -> str:
    return f"{text} (met)" if met else f"**{text}** (missed)"


def _in_range(front_vs_rods: dict) -> bool:
    """Whether the front's comparison with the rods lies inside their fit's range (older
    summaries without the field: inside, as they were judged)."""
    return front_vs_rods.get("in_range", True)


def _rods_cell(sc: dict) -> str:
    """The rods' runout at the built a, marked where it extrapolates their fit."""
    if sc.get("rods_in_range", True):
        return f"{sc['rods']:.2f}"
    return f"{sc['rods']:.2f} (extrapolated: outside the fit's 0.65 < a < 1.5; rods: H_inf = H_i)"


def _front_target(fr: dict) -> str:
    if _in_range(fr):
        return _mark(fr["met"], fmt(fr["deviation"], "{:+.0%}"))
    return f"{fmt(fr['deviation'], '{:+.0%}')} against an extrapolation (outside the fit's range: not a target)"


def _height_target(hv: dict | None) -> str:
    """H_inf/H_i where the rods' family states 1 (a < 0.65), met within one grain."""
    if hv is None:
        return ""
    if hv["mean"] is None or hv["deficit_grains"] is None:
        return _mark(False, "no final height")
    return _mark(hv["met"], f"{hv['mean']:.2f} ({_grains_off(hv['deficit_grains'])})")


def _grains_off(deficit: float) -> str:
    """``0.6 d below H_i`` / ``41.9 d above H_i`` (grains in flight at the end)."""
    return f"{abs(deficit):.1f} d {'below' if deficit >= 0 else 'above'} H_i"


def targets(doc) -> str:
    """The issue's targets per variant and a: value, and met or missed."""
    t = doc["targets"]
    rows = []
    for v in [v for v in VARIANTS if v in doc["aggregates"]]:
        for g in doc["aggregates"][v]:
            tg = g["targets"]
            fr, ra, re, rp = tg["front_vs_rods"], tg["farthest_over_front"], tg["rest_within_6_tau"], tg["repose_22_25"]
            rest = (f"{re['not_at_rest']} of {g['n_done']} not at rest" if re["not_at_rest"]
                    else f"max {re['max_tau']:.1f} tau" if re["max_tau"] is not None else DASH)  # fmt: skip
            rows.append([v, f"{g['a_nominal']:g}", _front_target(fr), _height_target(tg.get("height_vs_rods")),
                         _mark(ra["met"], fmt(ra["max"], "{:.2f}x")),
                         _mark(re["met"], rest),
                         _mark(rp["met"], fmt(rp["mean"], "{:.1f} deg"))])
        sp = doc["repose_spread"][v]
        rows.append([v, "all", "", "", "", "", _mark(sp["met"], "spread " + fmt(sp["spread_deg"], "{:.1f} deg"))
                     if sp["spread_deg"] is not None else "spread: needs two a"])
    lo, hi = t["repose_range_deg"]
    return table(["variant", "a", f"front vs rods (within {t['front_tolerance']:.0%}; 0.65 < a only)",
                  "height at the wall where the rods state H_inf/H_i = 1 (a < 0.65): within one grain",
                  f"farthest / front (<= {t['farthest_over_front']}x, worst seed)",
                  f"at rest within {t['rest_tau']:g} tau (every seed)",
                  f"repose {lo:g}-{hi:g} deg (mean; all a within {t['repose_spread_deg']:g} deg)"], rows)


#: where the profiles are sampled [x / L_i]
PROFILE_X = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)


def profiles(doc) -> str:
    """Ensemble-mean final surface height h/H_i at fixed x/L_i (0: beyond the deposit)."""
    rows = []
    for v in [v for v in VARIANTS if v in doc["aggregates"]]:
        for g in doc["aggregates"][v]:
            p = g["profile"]
            cells = []
            for x in PROFILE_X:
                if not p:
                    cells.append(DASH)
                    continue
                near = min(p, key=lambda q: abs(q[0] - x))
                cells.append("0" if x > p[-1][0] + 0.5 else f"{near[1]:.2f}")
            rows.append([v, f"{g['a_nominal']:g}", *cells])
    return table(["variant", "a", *[f"x/L_i = {x:g}" for x in PROFILE_X]], rows)


def runs(doc) -> str:
    """Each run of benchmarks/lab_series.py that the summary holds."""
    rows = []
    for r in doc["runs"]:
        la0, la1 = r.get("load_average_start"), r.get("load_average_end")
        rows.append([f"`{str(r.get('code_version'))[:12]}`", ",".join(r["variants"]),
                     ",".join(f"{a:g}" for a in r["aspects"]), ",".join(map(str, r["seeds"])) +
                     f" (a = 8: {','.join(map(str, r['seeds_a8']))})", str(r.get("workers") or DASH),
                     fmt(r.get("sweep_wall_s"), "{:.0f}"), fmt(la0[0] if la0 else None, "{:.1f}"),
                     fmt(la1[0] if la1 else None, "{:.1f}"), r.get("started", DASH)])  # fmt: skip
    return table(["code", "variants", "a", "seeds", "workers", "sweep wall [s]", "load start", "load end",
                  "started (UTC)"], rows)


def power_laws(doc) -> str:
    """The fitted (L_inf - L_i)/L_i = k a^n of each variant's ensemble-mean fronts."""
    rows = []
    for v in [v for v in VARIANTS if v in doc.get("power_law", {})]:
        p = doc["power_law"][v]
        if p["exponent"] is None:
            rows.append([v, DASH, DASH, f"{p['points']} a"])
            continue
        rows.append([v, f"{p['exponent']:.2f}", f"{p['prefactor']:.2f}",
                     f"{p['a_range'][0]:.2f}-{p['a_range'][1]:.2f} ({p['points']} a)"])
    rows.append(["true 2D rods (arXiv:1512.05180)", "0.96 / 0.73", "3.25 / 3.80", "0.65-1.5 / above"])
    rows.append(["quasi-2D beads (Lube et al. 2005)", "1 / 2/3", "1.2 / 1.9", "below / above 2.3"])
    return table(["", "exponent n", "prefactor k", "a range"], rows)


def misses(variant: str):
    """One line per missed target of ``variant`` and a, saying by how much."""

    def render(doc) -> str:
        t = doc["targets"]
        gs = doc["aggregates"].get(variant)
        if not gs:
            return f"* `{variant}`: not run yet."
        lines = []
        lo, hi = t["repose_range_deg"]
        for g in gs:
            tg, a, out = g["targets"], f"a = {g['a_nominal']:g}", []
            fr = tg["front_vs_rods"]
            if not _in_range(fr) and fr["deviation"] is not None:
                out.append(f"deposit front {g['normalised_runout_front']['mean']:.2f} against the rods' fit "
                           f"extrapolated to a = {g['a_mean']:.3f} ({g['scaling']['rods']:.2f}): "
                           f"{fr['deviation']:+.0%}, outside the fit's range 0.65 < a < 1.5, not a target")
                hv = tg.get("height_vs_rods")
                if hv and hv["mean"] is not None:
                    out.append(f"where the family states H_inf/H_i = 1: height at the wall {hv['mean']:.2f} H_i, "
                               f"{_grains_off(hv['deficit_grains'])} ({'within' if hv['met'] else '**more than**'} "
                               "one grain)")
            elif not fr["met"] and fr["deviation"] is not None:
                side = "short of" if fr["deviation"] < 0 else "beyond"
                out.append(f"deposit front {g['normalised_runout_front']['mean']:.2f} is {abs(fr['deviation']):.0%} "
                           f"{side} the rods' {g['scaling']['rods']:.2f} (allowed {t['front_tolerance']:.0%})")
            ra = tg["farthest_over_front"]
            if not ra["met"] and ra["max"] is not None:
                wall = " (a grain at the far wall)" if _farthest(g).endswith("(far wall)") else ""
                out.append(f"farthest grain {ra['max']:.1f}x the front{wall} (allowed {t['farthest_over_front']}x)")
            re = tg["rest_within_6_tau"]
            if not re["met"]:
                out.append(f"{re['not_at_rest']} of {g['n_done']} runs not at rest at {t['rest_tau']:g} tau"
                           if re["not_at_rest"] else f"at rest only after {re['max_tau']:.1f} tau")
            rp = tg["repose_22_25"]
            if not rp["met"] and rp["mean"] is not None:
                off = lo - rp["mean"] if rp["mean"] < lo else rp["mean"] - hi
                out.append(f"repose {rp['mean']:.1f} deg, {off:.1f} deg {'below' if rp['mean'] < lo else 'above'} "
                           f"{lo:g}-{hi:g}")
            if g["failed"]:
                out.append(f"{len(g['failed'])} of {g['n']} runs stopped early ({_why(g['failed'][0])})")
            lines.append(f"* {a}: " + ("; ".join(out) if out else "every target met") + ".")
        sp = doc["repose_spread"][variant]
        if sp["spread_deg"] is not None:
            lines.append(f"* repose over a: spread {sp['spread_deg']:.1f} deg "
                         f"({'within' if sp['met'] else 'more than'} {t['repose_spread_deg']:g} deg).")
        return "\n".join(lines)

    return render



def size_effect(doc) -> str:
    """benchmarks/lab_size_effect.py: one variant and a of the lab series at L_i = 40 d
    and at a wider column (each size's statistics from study.lab_series.aggregate)."""
    rows, versions, loads = [], set(), []
    for size, got in sorted(doc["sizes"].items(), key=lambda kv: int(kv[0])):
        g = got["aggregate"]
        if g is None:
            rows.append([f"{size} d"] + [DASH] * 8)
            continue
        fr = g["targets"]["front_vs_rods"]
        versions |= {str(r.get("code_version"))[:7] for r in got["rows"]}
        loads += [x for r in got["rows"] for x in (r.get("load_average_start"), r.get("load_average")) if x is not None]
        rows.append([f"{size} d", f"{g['n']} ({got['rows'][0]['n_particles']} grains)", _pm(g["aspect_ratio"], "{:.3f}"),
                     _pm(g["normalised_runout_front"]), f"{_rods_cell(g['scaling'])}: {fmt(fr['deviation'], '{:+.0%}')}",
                     _farthest(g), _pm(g["repose_deg"], "{:.1f}"), f"{g['n_rest']} of {g['n']}",
                     _pm(g["case_cpu_s"], "{:.0f}")])  # fmt: skip
    head = ["L_i", "seeds", "a (built)", "front (L-L_i)/L_i", "rods: front vs rods", "farthest (L-L_i)/L_i",
            "repose [deg]", "at rest within 6 tau", "CPU s per case"]  # fmt: skip
    load = f"; the cases' load {min(loads):.1f}-{max(loads):.1f}" if loads else ""
    return table(head, rows) + (f"\n\n({doc['variant']} variant, nominal a = {doc['a_nominal']:g}; front vs the true-2D "
                                f"rods' 3.25 a^0.96 at the built a (arXiv:1512.05180); code versions "
                                f"{', '.join(sorted(versions))}{load})")
