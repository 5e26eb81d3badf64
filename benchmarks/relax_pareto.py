"""Relaxation accuracy against time: prolate v = 0.8 and discocyte v = 0.6, every optimizer at
every resolution, and coarse-to-fine.

    python benchmarks/relax_pareto.py [--max-level 5] [--repeat 3] [--out benchmarks/results]

Reference e per shape: Richardson extrapolation (second order in h, h halving per level) of
tightly converged L-BFGS runs (gtol 1e-6) at the two finest levels, so the error shown is the
total error a user gets (discretisation + unfinished optimisation). The same runs give the
converged value at each of those levels. For each optimizer ("lbfgs" = default, "gradient" =
the plain H1 descent of the method paper, capped at ``--gradient-max-iter`` iterations) and icosphere level 2 ..
``--max-level`` the default stopping rule is timed ``--repeat`` times (median); the median
run's history draws the error-against-time trajectory (records at the constraint targets).
Coarse-to-fine starts at level 2 and refines to each finer level.

Writes relax_pareto.{json,md} and relax_pareto.png (one panel per shape). BLAS one thread.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from common import machine, time_to_band

SHAPES = {"prolate v=0.8": ("prolate", 0.8, 1.387), "discocyte v=0.6": ("oblate", 0.6, 1.957)}


def start(family, v, level):
    return helfrich.generators.branch_start(family, v, level)


def median_run(fn, repeat):
    runs = [fn() for _ in range(repeat)]
    wall = [r[1] for r in runs]
    med = statistics.median(wall)
    return min(runs, key=lambda r: abs(r[1] - med))[0], med, wall


def seconds_to_band(history, e_ref, band):
    hit = time_to_band(history, e_ref, band)
    return None if hit is None else hit[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-level", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--gradient-max-iter", type=int, default=1500)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--chart-only", action="store_true", help="redraw relax_pareto.png from the recorded relax_pareto.json")
    args = ap.parse_args(argv)
    if args.chart_only:
        rec = json.loads((Path(args.out) / "relax_pareto.json").read_text())
        chart(rec["rows"], rec["references"], Path(args.out) / "relax_pareto.png")
        return
    L = args.max_level
    rows, refs = [], {}
    with threadpool_limits(1):
        for name, (family, v, seifert) in SHAPES.items():
            conv = {lvl: helfrich.relax(start(family, v, lvl), reduced_volume=v, gtol=1e-6, ftol=1e-13, max_iter=6000)
                    for lvl in (L - 1, L)}
            e_ref = conv[L].e + (conv[L].e - conv[L - 1].e) / 3.0
            refs[name] = {"e_reference": e_ref, "seifert": seifert,
                          "converged": {str(k): {"e": r.e, "status": r.status, "iterations": r.iterations,
                                                 "vertices": r.mesh.n_vertices} for k, r in conv.items()}}
            print(name, refs[name], flush=True)
            for opt in ("lbfgs", "gradient"):
                for lvl in range(2, L + 1):
                    cap = 2000 if opt == "lbfgs" else args.gradient_max_iter
                    m0 = start(family, v, lvl)

                    def run():
                        r = helfrich.relax(m0, reduced_volume=v, optimizer=opt, max_iter=cap)
                        return r, r.wall_time_s
                    r, t, wall = median_run(run, args.repeat)
                    rows.append(row(name, opt, r.mesh.n_vertices, r.e, e_ref, t, wall, r.status, r.iterations,
                                    [(h["time_s"], h["e"]) for h in r.history if h["at_target"]],
                                    seconds_to_band(r.history, e_ref, 1e-2), seconds_to_band(r.history, e_ref, 2e-3)))
                    print(rows[-1]["label"], {k: rows[-1][k] for k in ("vertices", "seconds", "rel_error", "status")}, flush=True)
            for lvl in range(3, L + 1):
                m0 = start(family, v, 2)

                def run():
                    r = helfrich.relax_coarse_to_fine(m0, levels=lvl - 2, reduced_volume=v)
                    return r, sum(x["seconds"] for x in r.levels)
                r, t, wall = median_run(run, args.repeat)
                rows.append(row(name, "coarse-to-fine", r.mesh.n_vertices, r.e, e_ref, t, wall, r.status,
                                sum(x["iterations"] for x in r.levels), [], None, None))
                print(rows[-1]["label"], {k: rows[-1][k] for k in ("vertices", "seconds", "rel_error", "status")}, flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "relax_pareto.json").write_text(json.dumps({"meta": machine(repeat=args.repeat), "references": refs,
                                                       "rows": rows}, indent=1))
    table = markdown(rows, refs)
    (out / "relax_pareto.md").write_text(table)
    print("\n" + table)
    chart(rows, refs, out / "relax_pareto.png")


def row(shape, optimizer, nv, e, e_ref, t, wall, status, iterations, trajectory, t1, t02):
    return {"shape": shape, "optimizer": optimizer, "label": f"{shape} {optimizer} {nv}", "vertices": nv, "e": e,
            "rel_error": e / e_ref - 1, "seconds": t, "wall_times": wall, "status": status, "iterations": iterations,
            "seconds_to_1%": t1, "seconds_to_0.2%": t02, "trajectory": trajectory}


def fmt(x):
    return "never" if x is None else f"{x:.2f}"


def markdown(rows, refs):
    lines = []
    for shape, ref in refs.items():
        lines += [f"\n**{shape}**: reference e = {ref['e_reference']:.5f} (Richardson of converged levels; "
                  f"Seifert {ref['seifert']})\n",
                  "| optimizer | vertices | status | iterations | s (median) | e | error vs reference | s to 1 % | s to 0.2 % |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["shape"] == shape:
                lines.append(f"| {r['optimizer']} | {r['vertices']} | {r['status']} | {r['iterations']} | {r['seconds']:.2f} | "
                             f"{r['e']:.5f} | {r['rel_error']:+.2e} | {fmt(r['seconds_to_1%'])} | {fmt(r['seconds_to_0.2%'])} |")
    return "\n".join(lines) + "\n"


def chart(rows, refs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(refs), figsize=(7 * len(refs), 5.2), squeeze=False)
    colors = {"lbfgs": "C0", "gradient": "C3", "coarse-to-fine": "k"}
    for ax, (shape, ref) in zip(axes[0], refs.items()):
        e_ref = ref["e_reference"]
        sel = [r for r in rows if r["shape"] == shape]
        for opt in colors:
            pts = sorted((r["seconds"], abs(r["rel_error"]), r["vertices"]) for r in sel if r["optimizer"] == opt)
            if not pts:
                continue
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-" if opt != "coarse-to-fine" else "s--",
                      color=colors[opt], lw=2, label=f"{opt}: final (labels: vertices)")
            for t, e, n in pts:
                ax.annotate(f"{n} v", (t, e), fontsize=7, xytext=(3, 3), textcoords="offset points")
            for r in sel:
                if r["optimizer"] == opt and r["trajectory"]:
                    tr = [(t, max(abs(e / e_ref - 1), 1e-7)) for t, e in r["trajectory"] if t > 0]
                    ax.loglog(*zip(*tr), color=colors[opt], lw=0.7, alpha=0.45)
        ax.set(xlabel="wall time (s, median of repeats)", ylabel="|e / e_reference - 1|",
               title=f"{shape} (thin lines: error during each run)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
