"""Reference energies from axisymmetric shapes (helfrich.axisymmetric), beside the published
values they are compared with: Seifert, Berndl and Lipowsky's c0 = 0 prolates and oblates, their
c0 = 2.4 and 3.0 prolates, pears at those spontaneous curvatures, and stomatocytes with their
neck radii, each at increasing numbers of sine modes (the spectral convergence).

    python benchmarks/axisymmetric_references.py [--out benchmarks/results]

Writes axisymmetric_references.md and .json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from helfrich.axisymmetric import axisymmetric_shape
from helfrich.reference_data import SEIFERT_OBLATE, SEIFERT_PROLATE
from common import machine

SEIFERT_C0 = {(1.2, 0.75): 0.109, (1.2, 0.8): 0.123, (1.2, 0.9): 0.109,
              (1.5, 0.75): 0.211, (1.5, 0.8): 0.259, (1.5, 0.85): 0.283}
"""Seifert et al.'s c0 = 2.4 and 3.0 prolates, (H0, v) -> e, read off their figures (+-0.01)."""


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    rows, md = [], []
    with threadpool_limits(1):
        md += ["c0 = 0 (e, Δa; 24 and 32 modes agree to the digits shown):", "",
               "| v | prolate e | Seifert | Δa | oblate e | Seifert | Δa | s (both) |", "|---|---|---|---|---|---|---|---|"]
        for v in sorted(SEIFERT_PROLATE, reverse=True):
            (p, o), dt = timed(lambda: (axisymmetric_shape(v, "prolate", modes=32), axisymmetric_shape(v, "oblate", modes=32)))
            rows.append({"case": "c0=0", "v": v, "prolate": p.to_dict(), "oblate": o.to_dict(), "s": dt})
            md.append(f"| {v} | {p.energy:.5f} | {SEIFERT_PROLATE[v]} | {p.reduced_area_difference:.5f} | "
                      f"{o.energy:.5f} | {SEIFERT_OBLATE.get(v, '—')} | {o.reduced_area_difference:.5f} | {dt:.1f} |")
        md += ["", "c0 = 2H0 = 2.4 and 3.0: prolates (symmetric) and, from the pear start, the asymmetric branch:", "",
               "| H0 | v | prolate e | Seifert | pear-start e | its branch | its waist | s |", "|---|---|---|---|---|---|---|---|"]
        for H0 in (1.2, 1.5):
            for v in (0.9, 0.85, 0.8, 0.75, 0.72):
                (p, q), dt = timed(lambda: (axisymmetric_shape(v, "prolate", H0=H0, modes=48),
                                            axisymmetric_shape(v, "pear", H0=H0, modes=64)))
                rows.append({"case": "c0", "H0": H0, "v": v, "prolate": p.to_dict(), "pear": q.to_dict(), "s": dt})
                waist = f"{q.neck_radius:.3f}" if q.neck_radius else "—"
                md.append(f"| {H0} | {v} | {p.energy:.5f} | {SEIFERT_C0.get((H0, v), '—')} | {q.energy:.5f} | "
                          f"{q.branch}{'' if q.success else ' (not converged)'} | {waist} | {dt:.1f} |")
        md += ["", "Stomatocytes (c0 = 0), from the cup start, continued to more modes:", "",
               "| v | modes | e | neck radius | s |", "|---|---|---|---|---|"]
        for v in (0.6, 0.55, 0.5):
            s = None
            for k in (48, 64, 96, 128):
                s, dt = timed(lambda: axisymmetric_shape(v, s if s is not None else "stomatocyte", modes=k))
                rows.append({"case": "stomatocyte", "v": v, "modes": k, "shape": s.to_dict(), "s": dt})
                md.append(f"| {v} | {k} | {s.energy:.6f} | {s.neck_radius:.4f} | {dt:.1f} |")
    text = "`python benchmarks/axisymmetric_references.py`\n\n" + "\n".join(md) + "\n"
    (out / "axisymmetric_references.md").write_text(text)
    (out / "axisymmetric_references.json").write_text(json.dumps({"machine": machine(), "rows": rows}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
