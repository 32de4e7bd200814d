"""Lab-scale collapse series (issue 12) as a sweep: run it, reduce it, store it, plot it.

    python benchmarks/lab_series.py [--variants friction,contact] [--aspect 0.5,1,2]
        [--seeds 1,2,3] [--seeds-a8 1] [--scheduler tcp://HOST:PORT] [--workers N] [--out DIR]
    python benchmarks/lab_series.py --summarise-only      # no run: reduce the stored cases
    python benchmarks/lab_series.py --plot-only           # the plot from the stored summary
    python benchmarks/lab_series.py --reaggregate         # no run: the summary's statistics and
                                                          # targets again from its own rows

Cases: configs/sweeps/lab_series.toml (scenes configs/sweeps/lab_series/lab_<variant>_a<tag>.toml,
task sph_service.study.collapse:lab_case), restricted to the chosen variants and aspect
ratios, each with the chosen seeds (a = 8 with --seeds-a8: it is the costly one). The
sweep runner (docs/sweeps.md) runs them on a LocalCluster of --workers processes or on
--scheduler, into --out (default runs/sweeps/lab_series; resumable: a case whose key has a
result is not rerun; never committed). Then the rows of the run (with --summarise-only:
every stored row under --out of the chosen variants and a, the newest per scene and
seed, whatever code version computed it; each row names its code version) are reduced by sph_service.study.lab_series to the
summary docs/collapse/lab_series.json (the rows without state, ensemble mean and spread
per variant and a, the laboratory scalings, the targets, run metadata); the plot
docs/img/collapse_lab_runout.png is drawn from that JSON (:func:`plot`), and
docs/collapse.md quotes it (python -m sph_service.docs).

Rows of a (variant, a) found in the existing summary are kept unless this run produced
that (variant, a) again: the contact variant, run after a merge on a newer commit,
joins the paper and friction rows of an earlier commit (each row keeps its code version).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

SWEEP = os.path.join(ROOT, "configs", "sweeps", "lab_series.toml")
SUMMARY = os.path.join(ROOT, "docs", "collapse", "lab_series.json")
PLOT = os.path.join(ROOT, "docs", "img", "collapse_lab_runout.png")


def select_cases(sw, variants, aspects, seeds, seeds_a8, code):
    """The sweep's cases for the chosen variants and a, each with its seeds (the scene
    paths are absolute: load_sweep resolves them from the sweep file's folder)."""
    from sph_service.contact.lab_scenes import parse_name
    from sph_service.sweeps.cases import expand

    (axis,) = [ax for ax in sw.vary if ax.key == "base"]
    cases = []
    for value in axis.values:
        variant, a = parse_name(os.path.basename(value).removesuffix(".toml"))
        if variant not in variants or not any(abs(a - b) < 1e-9 for b in aspects):
            continue
        one = sw.model_copy(deep=True)
        one.vary = [replace_axis(axis, [value])]
        one.ensemble.seeds = list(seeds_a8 if a >= 8 else seeds)
        cases += expand(one, code)
    return [replace(c, index=i) for i, c in enumerate(cases)]


def stored_rows(out, variants, aspects) -> list[dict]:
    """The stored lab rows under ``out`` of the chosen variants and a, whatever code
    version computed them (the key hashes it): per scene and seed the newest result."""
    import glob

    best: dict = {}
    for path in glob.glob(os.path.join(out, "cases", "*", "result.json")):
        with open(path) as f:
            row = json.load(f)
        if row.get("variant") not in variants or not any(abs(row.get("a_nominal", -1) - a) < 1e-9 for a in aspects):
            continue
        k = (row["scene"], row.get("seed"))
        t = os.path.getmtime(path)
        if k not in best or t > best[k][0]:
            best[k] = (t, row)
    return [r for _, r in sorted(best.values(), key=lambda tr: (tr[1]["scene"], tr[1].get("seed") or 0))]


def replace_axis(axis, values):
    out = axis.model_copy()
    out.values = values
    return out


def write_summary(doc: dict, summary: str, plot_path: str) -> None:
    """Store the summary JSON and draw its plot."""
    os.makedirs(os.path.dirname(summary) or ".", exist_ok=True)
    with open(summary, "w") as f:
        json.dump(doc, f, indent=1)
    print(f"wrote {summary}")
    plot(doc, plot_path)
    print(f"wrote {plot_path}")


def main(argv=None) -> int:
    from sph_service.sweeps.cli import add_cluster_arguments
    from sph_service.threads import configure_threads

    configure_threads()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default="friction,contact",
                    help="comma list of paper, friction, contact")
    ap.add_argument("--aspect", default="0.5,1,2,4,8", help="comma list of nominal a")
    ap.add_argument("--seeds", default="1,2,3", help="jitter seeds of every a below 8")
    ap.add_argument("--seeds-a8", default="1", help="jitter seeds of a = 8")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "sweeps", "lab_series"), help="results folder")
    ap.add_argument("--summary", default=SUMMARY, help="summary JSON to update")
    ap.add_argument("--plot", default=PLOT, help="the runout plot (PNG)")
    ap.add_argument("--summarise-only", action="store_true", help="run nothing: reduce the stored cases")
    ap.add_argument("--plot-only", action="store_true", help="only draw the plot from --summary")
    ap.add_argument("--reaggregate", action="store_true",
                    help="run nothing, read no case: recompute --summary's statistics, scalings and targets from "
                         "its own rows with this code (rows and runs kept), then the plot")
    add_cluster_arguments(ap)
    args = ap.parse_args(argv)
    if args.plot_only:
        plot(load(args.summary), args.plot)
        return 0
    if args.reaggregate:
        from sph_service.study.lab_series import merge

        write_summary(merge(load(args.summary), {"rows": [], "runs": []}), args.summary, args.plot)
        return 0
    from sph_service.evidence import finish_metadata, run_metadata
    from sph_service.study.lab_series import merge, reduce_rows
    from sph_service.sweeps.cases import code_version
    from sph_service.sweeps.cli import run_sweep
    from sph_service.sweeps.spec import load_sweep

    variants = args.variants.split(",")
    aspects = [float(a) for a in args.aspect.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    seeds_a8 = [int(s) for s in args.seeds_a8.split(",")]
    meta = run_metadata()
    sw = load_sweep(SWEEP)
    code = code_version()
    cases = select_cases(sw, variants, aspects, seeds, seeds_a8, code)
    if not cases:
        ap.error("--variants/--aspect: no case of configs/sweeps/lab_series.toml selected")
    if args.summarise_only:
        rows = stored_rows(args.out, variants, aspects)
        wall, workers = None, None
    else:
        res = run_sweep(sw, cases, args.out, code, scheduler=args.scheduler, n_workers=args.workers, progress=True)
        rows, wall, workers = res.rows, res.wall_s, res.workers
    for r in rows:
        print(r.get("name"), r.get("status"), json.dumps({k: r.get(k) for k in (
            "normalised_runout_front", "normalised_runout_farthest", "final_height_over_H_i",
            "time_to_rest_after_gate_tau", "repose_deg", "case_wall_s", "load_average_start", "load_average")}))
    run = {**finish_metadata(meta), "code_version": code, "variants": variants, "aspects": aspects,
           "seeds": seeds, "seeds_a8": seeds_a8, "sweep_wall_s": wall, "workers": workers,
           "cases_found": len(rows), "cases_selected": len(cases)}  # fmt: skip
    new = reduce_rows(rows, run)
    write_summary(merge(load(args.summary) if os.path.isfile(args.summary) else None, new), args.summary, args.plot)
    return 0


def load(path):
    with open(path) as f:
        return json.load(f)


def plot(doc, path) -> None:
    """Runout of the deposit front (filled) and farthest grain (open) against a,
    log-log, ensemble mean with min-max bars, the laboratory scalings as lines; from the
    summary JSON only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(10.5, 4.6))
    a = np.geomspace(0.4, 10, 200)
    sc = doc["scalings"]
    rods = np.where(a < 1.5, 3.25 * a**0.96, 3.80 * a**0.73)
    fit = a > 0.65  # the rods' runout fit starts at a = 0.65 (below: H_inf = H_i, no runout fit)
    ax.plot(a[fit], rods[fit], "k-", lw=1.2, label=sc["rods"]["label"])
    ax.plot(a[~fit], rods[~fit], color="0.5", ls=(0, (1, 2)), lw=1.2,
            label="rods' fit extrapolated below a = 0.65 (not a target; there H_inf = H_i)")
    ax.fill_between(a[fit], 0.75 * rods[fit], 1.25 * rods[fit], color="0.9", label="rods +- 25 %")
    ax.plot(a, np.where(a < 2.3, 1.2 * a, 1.9 * a ** (2 / 3)), "k--", lw=1.0, label=sc["lube"]["label"])
    ax.plot(a[a <= 2.3], 1.8 * a[a <= 2.3], "k:", lw=1.0, label=sc["band"]["label"])
    colours = {"paper": "tab:red", "friction": "tab:blue", "contact": "tab:green"}
    for variant, agg in doc["aggregates"].items():
        aa = np.array([g["a_mean"] for g in agg])
        for key, mk, fill in (("normalised_runout_front", "o", True), ("normalised_runout_farthest", "s", False)):
            m = np.array([g[key]["mean"] for g in agg])
            lo = m - np.array([g[key]["min"] for g in agg])
            hi = np.array([g[key]["max"] for g in agg]) - m
            ok = m > 0
            ax.errorbar(aa[ok], m[ok], yerr=[lo[ok], hi[ok]], fmt=mk + "-" if fill else mk + ":",
                        color=colours.get(variant), mfc=colours.get(variant) if fill else "none", capsize=3,
                        lw=1.0, label=f"{variant}: {'deposit front' if fill else 'farthest grain'}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("a = H_i / L_i")
    ax.set_ylabel("(L_inf - L_i) / L_i")
    ax.set_title(f"Lab-scale collapse, L_i = {doc['per_layer']} grains: ensemble mean, min-max bars", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.subplots_adjust(left=0.07, right=0.55, bottom=0.12, top=0.92)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=90, bbox_inches="tight")


if __name__ == "__main__":
    raise SystemExit(main())
