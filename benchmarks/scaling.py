"""Time per relaxation iteration against mesh size (log-log, fitted exponent) and peak memory.

    python benchmarks/scaling.py [--min-level 3] [--max-level 7] [--iterations 40] [--repeat 3]
                                 [--traced-iterations 5] [--name scaling]
                                 [--reused-direct-max N,N,...]
    python benchmarks/scaling.py --chart-only      (redraw scaling.png from scaling.json)

Prolate v = 0.9 from the (1, 1, 1.6) ellipsoid at icosphere levels 3 .. max-level; each run does
``--iterations`` L-BFGS iterations at the target (the homotopy is skipped by starting at the
target volume; 40 = two refactorization periods of the metric at 164k vertices, four at 41k, so
the factorization is amortized as in a real run). Time per iteration is the iterations' own
clock, without the final report (cross-check energy, quality, self-intersection test). Each size runs in a fresh process (median of ``--repeat`` runs) that also reports its
peak resident memory (ru_maxrss, which includes SuperLU's factors) and tracemalloc's peak of
NumPy/SciPy arrays. BLAS one thread. Writes scaling.{json,md} and scaling.png.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
from pathlib import Path

import numpy as np

from common import machine


def one_size(level, iterations, traced_iterations, direct_max, queue):
    import resource
    import tracemalloc

    from threadpoolctl import threadpool_limits

    import helfrich
    from helfrich import solvers

    if direct_max is not None:  # where the relaxation's metric switches from its LU factor to multigrid
        solvers.REUSED_DIRECT_MAX_UNKNOWNS = direct_max
    with threadpool_limits(1):
        start = helfrich.ellipsoid(1, 1, 1.6, resolution=level)
        tracemalloc.start()  # the peak is reached within the first refactorization period
        helfrich.relax(start, max_iter=traced_iterations, gtol=0, ftol=0, redistribute_every=0)
        traced = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        r = helfrich.relax(start, max_iter=iterations, gtol=0, ftol=0, redistribute_every=0)  # untraced timing
    # the iterations' own time (the last record's clock), without the final report (the
    # cross-check energy, quality figures and the self-intersection test)
    per_it = r.history[-1]["time_s"] / len(r.history)
    metric = "direct" if start.n_vertices <= solvers.REUSED_DIRECT_MAX_UNKNOWNS else "amg"
    queue.put({"faces": start.n_faces, "vertices": start.n_vertices, "metric": metric, "s_per_iteration": per_it,
               "s_per_iteration_with_report": r.wall_time_s / r.iterations,
               "iterations": r.iterations, "traced_peak_MiB": traced,
               "rss_peak_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})


def run_in_child(level, iterations, traced_iterations, direct_max=None):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=one_size, args=(level, iterations, traced_iterations, direct_max, q))
    p.start()
    out = q.get()
    p.join()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--min-level", type=int, default=3)
    ap.add_argument("--max-level", type=int, default=7)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--traced-iterations", type=int, default=5,
                    help="iterations of the run under tracemalloc (the arrays' peak is reached in the first)")
    ap.add_argument("--name", default="scaling", help="output stem: NAME.json, NAME.md, NAME.png")
    ap.add_argument("--reused-direct-max", default=None,
                    help="comma-separated values of helfrich.solvers.REUSED_DIRECT_MAX_UNKNOWNS: every size "
                         "runs once per value (0: the multigrid metric at every size)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--chart-only", action="store_true", help="redraw the chart from the recorded scaling.json")
    args = ap.parse_args(argv)
    if args.chart_only:
        rec = json.loads((Path(args.out) / f"{args.name}.json").read_text())
        chart(rec["rows"], rec["exponent"], Path(args.out) / f"{args.name}.png")
        return
    rows = []
    limits = [None] if args.reused_direct_max is None else [int(x) for x in args.reused_direct_max.split(",")]
    for level, limit in ((lv, lim) for lv in range(args.min_level, args.max_level + 1) for lim in limits):
        runs = [run_in_child(level, args.iterations, args.traced_iterations, limit) for _ in range(args.repeat)]
        row = dict(runs[0])
        row["s_per_iteration"] = statistics.median(r["s_per_iteration"] for r in runs)
        row["s_per_iteration_runs"] = [r["s_per_iteration"] for r in runs]
        row["rss_peak_MiB"] = statistics.median(r["rss_peak_MiB"] for r in runs)
        rows.append(row)
        print(row, flush=True)
    f = np.array([r["faces"] for r in rows], float)
    t = np.array([r["s_per_iteration"] for r in rows])
    one_path = len(limits) == 1  # several metric paths per size: a table, no fit or chart
    fit = float(np.polyfit(np.log(f[1:]), np.log(t[1:]), 1)[0]) if len(rows) > 2 and one_path else float("nan")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = machine(repeat=args.repeat, iterations=args.iterations, traced_iterations=args.traced_iterations)
    (out / f"{args.name}.json").write_text(json.dumps({"meta": meta,
                                                  "rows": rows, "exponent": fit}, indent=1))
    lines = ["| faces | metric | s per iteration (median) | per 1M faces | peak RSS MiB | traced arrays MiB |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['faces']} | {r.get('metric', '')} | {r['s_per_iteration']:.4f} | "
                     f"{r['s_per_iteration'] / r['faces'] * 1e6:.2f} | "
                     f"{r['rss_peak_MiB']:.0f} | {r['traced_peak_MiB']:.0f} |")
    lines.append(f"\nfitted exponent (time per iteration ~ faces^p, sizes above the smallest): p = {fit:.2f}")
    table = "\n".join(lines) + "\n"
    (out / f"{args.name}.md").write_text(table)
    print("\n" + table)
    if one_path and len(rows) > 1:  # a chart of one size says nothing (and has no slope to draw)
        chart(rows, fit, out / f"{args.name}.png")


def chart(rows, fit, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.array([r["faces"] for r in rows], float)
    t = np.array([r["s_per_iteration"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].loglog(f, t, "o-", label=f"helfrich relax (fitted p = {fit:.2f})")
    ax[0].loglog(f, t[1] * f / f[1], "k--", lw=0.8, label="linear")
    ax[0].set(xlabel="faces", ylabel="s per L-BFGS iteration", title="time per iteration")
    ax[1].loglog(f, [r["rss_peak_MiB"] for r in rows], "s-", label="peak RSS")
    ax[1].loglog(f, [max(r["traced_peak_MiB"], 1e-3) for r in rows], "^-", label="NumPy/SciPy arrays (tracemalloc)")
    # "MiB" at 100 dpi read as "MIB": a larger label, spelled out
    ax[1].set(xlabel="faces", title="peak memory")
    ax[1].set_ylabel("memory (MiB = 2**20 bytes)", fontsize=11)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
