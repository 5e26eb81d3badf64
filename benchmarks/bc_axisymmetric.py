"""The bilayer-coupling phase diagram from axisymmetric branches: Seifert, Berndl and Lipowsky's
method (their diagram is made of surfaces of revolution), computed with
:mod:`helfrich.axisymmetric`, which shares no code with the mesh discretization.

    python benchmarks/bc_axisymmetric.py [--volumes 0.75,0.8,0.85,0.9,0.95]
                                         [--area-differences 0.98:1.20:0.01] [--modes 48]
                                         [--workers 2] [--mesh-report bc_phase_newton_diagram.md]
                                         [--mesh-label "mesh sweep (642 vertices)"] [--replot]
                                         [--name bc_axisymmetric] [--out benchmarks/results]

For each v, every branch is anchored at one equilibrium and continued along Δa through the
grid, each point from the previous one (up and down from the anchor), until the continuation
fails or the shape leaves the branch:
- prolate and oblate: the SC (H0 = 0) equilibrium at v, up-down symmetric (even modes);
- pear: the BC equilibrium from the pear start at Δa = (prolate anchor) + 0.03, all modes;
- prolate, free and oblate, free: the same anchors kicked up-down asymmetric, all modes (they
  leave a symmetric branch where it is a saddle: onto pears, or onto cups);
- stomatocyte: the SC equilibrium from the cup start (at v <= 0.85, continued in v above), all
  modes.
The ground state at a grid point is the branch of lowest e there. ``--mesh-report`` names a
mesh sweep's report (benchmarks/bc_phase_diagram.py) whose ground states are compared point by
point. Writes NAME.json, NAME.md and NAME.png (regions over the exact two-sphere limit
lines L_ves and L_sto).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import re
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from helfrich.axisymmetric import axisymmetric_shape
from common import machine

BRANCHES = ("prolate", "oblate", "pear", "stomatocyte")
FOLLOWED = ("prolate", "oblate", "prolate, free", "oblate, free", "pear", "stomatocyte")
"""The continuations per v. "prolate" and "oblate" keep up-down symmetry; the "free" ones start
from the same SC anchors with a small up-down asymmetric kick (a_1 = 1e-3) and all modes, so
that where the symmetric branch is a saddle they leave it downhill (onto pears, or cups)."""


def _grid(spec: str) -> list[float]:
    if ":" in spec:
        lo, hi, step = (float(x) for x in spec.split(":"))
        return [round(x, 6) for x in np.arange(lo, hi + 0.5 * step, step)]
    return [float(x) for x in spec.split(",")]


def _anchor(followed, v, modes):
    if followed in ("prolate", "oblate"):
        return axisymmetric_shape(v, followed, modes=modes)
    if followed in ("prolate, free", "oblate, free"):
        s = axisymmetric_shape(v, followed.split(",")[0], modes=modes)
        s.coefficients = s.coefficients.copy()
        s.coefficients[1] += 1e-3
        return axisymmetric_shape(v, s, modes=modes, symmetric=False)
    if followed == "pear":
        prolate_da = axisymmetric_shape(v, "prolate", modes=modes).reduced_area_difference
        return axisymmetric_shape(v, "pear", reduced_area_difference=prolate_da + 0.03, modes=modes)
    return axisymmetric_shape(v, "stomatocyte", modes=modes)


def follow(job) -> list[dict]:
    """Every grid point of one continuation at one v, from its anchor up and down in Δa."""
    v, followed, grid, modes = job
    rows = []
    t = time.perf_counter()
    free = followed.endswith("free") or followed in ("pear", "stomatocyte")
    with threadpool_limits(1):
        anchor = _anchor(followed, v, modes)
        if not anchor.success or (followed in BRANCHES and anchor.branch != followed):
            return [{"v": v, "followed": followed, "anchor_failed": anchor.message, "anchor_branch": anchor.branch}]
        da0 = anchor.reduced_area_difference
        up = [d for d in grid if d >= da0]
        down = [d for d in reversed(grid) if d < da0]
        for side in (up, down):
            cur = anchor
            for da in side:
                s = axisymmetric_shape(v, cur, reduced_area_difference=da, modes=modes,
                                       symmetric=False if free else None)
                row = {"v": v, "da": da, "followed": followed, "found": s.branch, "success": s.success, "e": s.energy,
                       "neck_radius": s.neck_radius}
                # a symmetric continuation ends where its shape leaves the branch, a free one
                # only where a step fails
                if not s.success or (not free and s.branch != followed):
                    rows.append({**row, "message": s.message, "end": True})
                    break
                rows.append(row)
                cur = s
    for r in rows:
        r["seconds_branch"] = round(time.perf_counter() - t, 1)
    return rows


def pear_transition(job) -> dict:
    """Where the prolate of revolution becomes unstable as Δa rises above the SC prolate line
    (Seifert's C_pear): the symmetric BC prolate is continued in Δa steps doubling from 1e-5 until
    the lowest eigenvalue of its second variation within surfaces of revolution (all modes; the
    unstable mode is the odd, pear-like one) turns negative, and the sign change is bisected
    eight times."""
    v, modes = job
    with threadpool_limits(1):
        sc = axisymmetric_shape(v, "prolate", modes=modes, eigenvalues=1)
        da0, lo, hi, last = sc.reduced_area_difference, 0.0, None, sc
        if sc.eigenvalues[0] < 0:
            return {"v": v, "da_sc": da0, "failed": "the SC prolate itself is unstable"}
        d = 1e-5
        while d < 0.2:
            s = axisymmetric_shape(v, last, reduced_area_difference=da0 + d, modes=modes, eigenvalues=1)
            if not s.success:
                return {"v": v, "da_sc": da0, "failed": s.message}
            if s.eigenvalues[0] < 0:
                hi = d
                break
            lo, last, d = d, s, 2 * d
        if hi is None:
            return {"v": v, "da_sc": da0, "da_pear": None}
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            s = axisymmetric_shape(v, last, reduced_area_difference=da0 + mid, modes=modes, eigenvalues=1)
            if s.success and s.eigenvalues[0] >= 0:
                lo, last = mid, s
            else:
                hi = mid
    return {"v": v, "da_sc": da0, "da_pear": da0 + 0.5 * (lo + hi), "bracket": [da0 + lo, da0 + hi],
            "e_sc": sc.energy}


def ground_states(rows):
    best = {}
    for r in rows:
        if not r.get("success") or r.get("end"):
            continue
        key = (r["v"], r["da"])
        best.setdefault(key, {})
        b = r["found"]
        best[key][b] = min(best[key].get(b, np.inf), r["e"])  # one entry per branch found
    return {k: sorted((e, b) for b, e in v.items()) for k, v in best.items()}


def mesh_ground_states(report: Path, e_floor):
    """(v, Δa) -> (branch, e) of the lowest point of a mesh sweep's report
    (benchmarks/bc_phase_diagram.py's NAME_diagram.md) that converged, is stable, whose
    cross-check energy (another estimator) agrees to 1 %, that the report does not list as
    faceted, and whose e is not below ``e_floor(v) - 0.01``, the SC (H0 = 0) minimum at that v,
    which no smooth shape undercuts."""
    out = {}
    if not report.exists():
        return out
    text = report.read_text()
    faceted = set()  # (start, v, Δa) the report lists as faceted
    for line in text.splitlines():
        if line.startswith("faceted"):
            start = re.search(r": (\w+) start at", line)
            for v, da in re.findall(r"v = ([0-9.]+), da = ([0-9.]+)", line):
                faceted.add((start.group(1) if start else None, round(float(v), 3), round(float(da), 3)))
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 12 or cells[0] in ("start", "---"):
            continue
        try:
            v, da, e, e_check = float(cells[3]), float(cells[4]), float(cells[8]), float(cells[9])
        except ValueError:
            continue
        if cells[5] != "converged" or cells[6] != "stable" or abs(e_check / e - 1) > 0.01:
            continue
        if e < e_floor(v) - 0.01 or (cells[0], round(v, 3), round(da, 3)) in faceted:
            continue
        key = (round(v, 3), round(da, 3))
        if key not in out or e < out[key][1]:
            out[key] = (cells[7], e)
    return out


def chart(rows, gs, path, mesh=None, mesh_label="mesh sweep"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from helfrich.charts import COLORS, MARKERS, area_difference_references

    fig, axx = plt.subplots(figsize=(8, 7.6))
    area_difference_references(axx)
    seen = set()
    for (v, da), entries in sorted(gs.items()):
        e, b = entries[0]
        axx.plot(v, da, MARKERS.get(b, "D"), color=COLORS.get(b, "k"), ms=6, alpha=0.85,
                 label=f"axisymmetric ground state: {b}" if b not in seen else None)
        seen.add(b)
    cp = sorted((r["v"], r["da_pear"]) for r in rows if r.get("followed") == "pear transition" and r.get("da_pear"))
    if cp:
        axx.plot(*zip(*cp), "-", color=COLORS["pear"], lw=1.5,
                 label="C_pear: above it the prolate of revolution is unstable to pears")
    if mesh:
        seen = set()
        for (v, da), (b, e) in mesh.items():
            ref = gs.get((v, da))
            if ref and e < ref[0][0] * 0.99:  # below every surface of revolution found there
                b = f"{b}, below every axisymmetric branch"
                style = dict(marker="o", mfc="none", color="k", ms=13, mew=2.0)
            else:
                style = dict(marker=MARKERS.get(b, "D"), mfc="none", color=COLORS.get(b, "k"), ms=9, mew=1.5)
            axx.plot(v + 0.006, da, ls="none", label=f"{mesh_label}: {b}" if b not in seen else None, **style)
            seen.add(b)
    vs = [k[0] for k in gs]
    das = [k[1] for k in gs]
    if vs:
        axx.set_xlim(min(vs) - 0.04, 1.01)
        axx.set_ylim(min(das) - 0.02, max(das) + 0.04)
    axx.set(xlabel="reduced volume v", ylabel="reduced area difference Δa = M / (4π R0)",
            title="bilayer-coupling phase diagram (axisymmetric branches)")
    axx.grid(alpha=0.3)
    axx.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def report(rows, gs, mesh, cmd) -> str:
    lines = [f"`{cmd}`", "", "| v | Δa | ground state | e | next branch, gap | mesh sweep ground state (e) |",
             "|---|---|---|---|---|---|"]
    for (v, da), entries in sorted(gs.items(), key=lambda kv: (-kv[0][0], kv[0][1])):
        e, b = entries[0]
        nxt = f"{entries[1][1]}, +{entries[1][0] - e:.4f}" if len(entries) > 1 else "—"
        m = mesh.get((round(v, 3), round(da, 3))) if mesh else None
        mtxt = f"{m[0]} ({m[1]:.4f})" if m else "—"
        if m and m[1] < e * 0.99:
            mtxt += ", below every axisymmetric branch"
        elif m:
            mtxt += f", {m[1] / e - 1:+.2%}"
        lines.append(f"| {v} | {da:.2f} | {b} | {e:.4f} | {nxt} | {mtxt} |")
    tr = sorted((r for r in rows if r.get("followed") == "pear transition"), key=lambda r: -r["v"])
    if tr:
        lines += ["", "The prolate strip: the SC prolate line and, above it, where the prolate of revolution becomes "
                  "unstable to pears (C_pear: its lowest eigenvalue changes sign, bisected to the bracket shown):", "",
                  "| v | SC prolate Δa | C_pear Δa | width |", "|---|---|---|---|"]
        for r in tr:
            if r.get("da_pear"):
                lines.append(f"| {r['v']} | {r['da_sc']:.5f} | {r['da_pear']:.5f} "
                             f"([{r['bracket'][0]:.5f}, {r['bracket'][1]:.5f}]) | {r['da_pear'] - r['da_sc']:.5f} |")
            else:
                lines.append(f"| {r['v']} | {r['da_sc']:.5f} | {r.get('failed', 'not found below +0.2')} | |")
    ends = [r for r in rows if r.get("end")]
    lines += ["", "Where each branch's continuation ended (the next grid point failed or left the branch):", ""]
    for r in sorted(ends, key=lambda r: (r["v"], r["followed"], r["da"])):
        lines.append(f"- v = {r['v']}, {r['followed']}: at Δa = {r['da']:.2f} "
                     f"({'became ' + r['found'] if r['success'] else r['message']})")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--volumes", default="0.75,0.8,0.85,0.9,0.95")
    ap.add_argument("--area-differences", default="0.98:1.20:0.01", help="list a,b,c or range lo:hi:step")
    ap.add_argument("--modes", type=int, default=48)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mesh-report", default="bc_phase_newton_diagram.md",
                    help="a bc_phase_diagram.py report (in --out) to compare with; '' for none")
    ap.add_argument("--mesh-label", default="mesh sweep (642 vertices)", help="the mesh sweep's name on the chart")
    ap.add_argument("--name", default="bc_axisymmetric")
    ap.add_argument("--replot", action="store_true", help="redraw the report and chart from NAME.json")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    vs, grid = _grid(args.volumes), _grid(args.area_differences)
    if args.replot:
        saved = json.loads((out / f"{args.name}.json").read_text())
        rows, wall = saved["rows"], saved["wall_s"]
    else:
        jobs = [(v, b, grid, args.modes) for v in vs for b in FOLLOWED]
        t = time.perf_counter()
        with mp.get_context("spawn").Pool(args.workers) as pool:
            rows = [r for part in pool.map(follow, jobs, chunksize=1) for r in part]
            transitions = pool.map(pear_transition, [(v, args.modes) for v in vs], chunksize=1)
        wall = time.perf_counter() - t
        rows += [{"followed": "pear transition", **tr} for tr in transitions]
        for v in vs:  # the SC anchors, for the chart's SC lines
            for b in ("prolate", "oblate"):
                s = axisymmetric_shape(v, b, modes=args.modes)
                rows.append({"v": v, "followed": b, "anchor_da": s.reduced_area_difference, "anchor_e": s.energy})
    gs = ground_states(rows)
    floor = {r["v"]: r["anchor_e"] for r in rows if r.get("anchor_e") is not None and r["followed"] == "prolate"}
    floor_o = {r["v"]: r["anchor_e"] for r in rows if r.get("anchor_e") is not None and r["followed"] == "oblate"}

    def e_floor(v):  # the lower of the SC prolate and oblate at v (interpolated between grid v)
        vs_ = sorted(floor)
        return float(np.interp(v, vs_, [min(floor[x], floor_o[x]) for x in vs_]))

    mesh = mesh_ground_states(out / args.mesh_report, e_floor) if args.mesh_report else {}
    cmd = "python benchmarks/bc_axisymmetric.py " + " ".join(argv if argv is not None else __import__("sys").argv[1:])
    if args.replot:
        cmd = saved.get("command", "python benchmarks/bc_axisymmetric.py")
    text = report(rows, gs, mesh, cmd.strip())
    (out / f"{args.name}.md").write_text(text)
    if not args.replot:
        (out / f"{args.name}.json").write_text(json.dumps({"machine": machine(), "command": cmd.strip(), "wall_s": wall,
                                                                  "rows": rows}, indent=1))
    chart(rows, gs, out / f"{args.name}.png", mesh, args.mesh_label)
    print(text)
    print(f"wall time {wall:.0f} s")


if __name__ == "__main__":
    main()
