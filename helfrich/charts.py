"""Matplotlib charts (headless Agg backend): relaxation history, convergence, accuracy against
time, phase diagram. Plotting only: the data come from :mod:`helfrich.studies` or a run.

Needs the ``viz`` extra (``pip install 'helfrich[viz]'``); without matplotlib every chart
raises ``ImportError`` with that one-line advice.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from .io import atomic_path
from .reference_data import SEIFERT_OBLATE, SEIFERT_PROLATE, STOMATOCYTE_E, two_sphere_limit

__all__ = ["history_chart", "convergence_chart", "pareto_chart", "phase_diagram_chart", "area_difference_chart",
           "area_difference_references"]

VIZ_HINT = "charts need matplotlib: pip install 'helfrich[viz]'"


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ImportError(VIZ_HINT) from None

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    """Lay out, write atomically as PNG and close ``fig``."""
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    _pyplot().close(fig)
    return path


def history_chart(history, path, *, title: str | None = None, e_reference: float | None = None) -> Path:
    """Energy, reduced volume and gradient norm per iteration of a relaxation, as a PNG; a
    fourth panel shows the neck radius at the iterations that measured one (``neck_radius``),
    for a run whose shape has a neck.

    ``history`` is ``RelaxResult.history`` (or the lines of the CLI's ``.history.jsonl``).
    """
    if not history:
        raise ValueError("history is empty: nothing to plot")
    plt = _pyplot()
    it = [h["iteration"] for h in history]
    necks = [(h["iteration"], h["neck_radius"]) for h in history if h.get("neck_radius") is not None]
    fig, ax = plt.subplots(1, 4 if necks else 3, figsize=(17 if necks else 13, 3.8))
    if necks:
        ax[3].semilogy(*zip(*necks), "o-", ms=3, lw=1, color="tab:purple")
        ax[3].set(xlabel="iteration", ylabel="neck radius (length units)", title="neck")
    ax[0].plot(it, [h["e"] for h in history], lw=1.5)
    if e_reference is not None:
        ax[0].axhline(e_reference, color="k", ls="--", lw=1, label=f"reference {e_reference:g}")
        ax[0].legend()
    ax[0].set(xlabel="iteration", ylabel="e = W / (8 pi kappa_b)", title="bending energy")
    ax[1].plot(it, [h["reduced_volume"] for h in history], lw=1.5, color="tab:green")
    ax[1].set(xlabel="iteration", ylabel="reduced volume v", title="constraint")
    # JSON histories hold null where a figure was not defined (NaN in memory)
    gnorm = [np.nan if h["gradient_norm"] is None else max(h["gradient_norm"], 1e-300) for h in history]
    ax[2].semilogy(it, gnorm, lw=1, color="tab:red")
    ax[2].set(xlabel="iteration", ylabel="dual norm of constrained gradient", title="stationarity")
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _fit_rate(h, err):
    return float(np.polyfit(np.log(h), np.log(np.abs(err)), 1)[0])


def convergence_chart(rows, path, *, title: str | None = None) -> Path:
    """``|relative energy error|`` against h (log-log), one line per method, fitted rates in the legend."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["h"], abs(r["rel_error"])) for r in rows if r["method"] == method)
        h, err = zip(*pts)
        ax.loglog(h, err, "o-", label=f"{method} (rate {_fit_rate(h, err):.2f})")
    ax.set(xlabel="h = sqrt(area / faces)", ylabel="|relative energy error|", title=title or "energy convergence")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


def pareto_chart(rows, path, *, title: str | None = None,
                 xlabel: str = "wall time of curvature + energy (s)") -> Path:
    """Accuracy against wall time: one marker per (method, size), lines per method."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["seconds"], abs(r["rel_error"]), r["n_vertices"]) for r in rows if r["method"] == method)
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=method)
        for t, e, n in pts:
            ax.annotate(f"{n} v", (t, e), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set(xlabel=xlabel, ylabel="|relative energy error|", title=title or "accuracy against time")
    ax.text(0.01, 0.01, "point labels: mesh vertices (v)", transform=ax.transAxes, fontsize=8, color="0.35")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


FACETED_LABEL = "faceted result (an unresolved crease or cone, not a shape)"


def _plot_points(ax, points, markers, colors) -> None:
    """One series per branch; points ``(x, y, branch[, unstable[, faceted]])``, the unstable ones
    (a negative eigenvalue of the second variation) drawn open. Faceted results (an edge far
    sharper than the rest of the mesh, :func:`helfrich.optimize.unresolved_edge`) are no point of
    any branch: they are drawn as grey crosses in a series of their own."""
    faceted = [(p[0], p[1]) for p in points if len(p) > 4 and bool(p[4])]
    points = [p for p in points if not (len(p) > 4 and bool(p[4]))]
    for branch in dict.fromkeys(p[2] for p in points):
        style = dict(color=colors[branch]) if branch in colors else {}
        for unstable in (False, True):
            pv = [(p[0], p[1]) for p in points if p[2] == branch and (len(p) > 3 and bool(p[3])) == unstable]
            if pv:
                line = ax.plot(*zip(*pv), markers.get(branch, "D"), ms=8 if colors else 7,
                               label=f"helfrich {branch}" + (" (unstable)" if unstable else ""),
                               **({**style, "mfc": "none"} if unstable else style))[0]
                style.setdefault("color", line.get_color())
    if faceted:
        ax.plot(*zip(*faceted), "x", color="0.35", ms=7, label=FACETED_LABEL)


@lru_cache(maxsize=1)
def _revolution_branches():
    """The c0 = 0 prolate and oblate branches of surfaces of revolution, v = 0.99 ... 0.55, as
    v -> (e, Δa) (helfrich.axisymmetric; about a second, once per process)."""
    from .axisymmetric import branch_shapes

    volumes = np.round(np.arange(0.99, 0.545, -0.01), 3)
    return {b: {v: (s.energy, s.reduced_area_difference) for v, s in branch_shapes(volumes, b).items()}
            for b in ("prolate", "oblate")}


def phase_diagram_chart(points, path, *, title: str | None = None, notes=()) -> Path:
    """e against reduced volume: computed points ``[(v, e, branch[, unstable[, faceted]]), ...]``
    over the c0 = 0 prolate and oblate branches of surfaces of revolution
    (:mod:`helfrich.axisymmetric`, lines) and Seifert's values read off their figure (small
    crosses); unstable points (saddles) are drawn open, faceted results as grey crosses outside
    every branch. Seifert's stomatocyte level (~1.98) is drawn only where no stomatocyte was
    computed. ``notes`` (lines of text, e.g. the requested branches not reached) are written on
    the chart."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for b, style in (("prolate", "-"), ("oblate", "--")):
        ref = _revolution_branches()[b]
        v = sorted(ref)
        ax.plot(v, [ref[x][0] for x in v], style, color="0.4", lw=1.2, label=f"{b}, surfaces of revolution")
    for ref, name in ((SEIFERT_PROLATE, "prolate"), (SEIFERT_OBLATE, "oblate")):
        v = sorted(ref)
        ax.plot(v, [ref[x] for x in v], "x", color="0.55", ms=4, label=f"Seifert {name} (read off)")
    if not any(p[2] == "stomatocyte" for p in points):
        ax.plot([0.5, 0.59], [STOMATOCYTE_E] * 2, ":", color="0.4", lw=1.2, label="stomatocyte (~1.98, Seifert)")
    markers = {"prolate": "o", "oblate": "s", "discocyte": "s", "stomatocyte": "^"}
    _plot_points(ax, points, markers, {})
    ax.set(xlabel="reduced volume v", ylabel="e = W / (8 pi kappa_b)", title=title or "phase diagram, c0 = 0")
    if notes:
        ax.text(0.99, 0.99, "\n".join(notes), transform=ax.transAxes, ha="right", va="top", fontsize=7,
                color="tab:red", wrap=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


MARKERS = {"prolate": "o", "pear": "P", "oblate": "s", "stomatocyte": "^", "sphere": "*", "triaxial": "X"}
COLORS = {"prolate": "tab:orange", "pear": "tab:green", "oblate": "tab:blue", "stomatocyte": "tab:red",
          "sphere": "tab:gray", "triaxial": "tab:purple"}


def area_difference_references(ax) -> None:
    """Draw on a (v, Delta a) axes the lines every BC diagram is read against: the exact limit
    shapes L_ves and L_sto, and the Δa of the c0 = 0 SC prolates and oblates of revolution."""
    x = np.linspace(1e-3, 1.0, 200)
    for inside, name, style in ((False, "limit shapes L_ves (bud outside)", "-"),
                                (True, "limit shapes L_sto (sphere inside)", "--")):
        v, da = two_sphere_limit(x, inside)
        ax.plot(v, da, style, color="0.4", lw=1.2, label=name)
    for b in ("prolate", "oblate"):
        ref = _revolution_branches()[b]
        v = sorted(ref)
        ax.plot(v, [ref[x][1] for x in v], ":", color=COLORS[b], lw=1.5, label=f"SC {b}s (H0 = 0), surfaces of revolution")


def area_difference_chart(points, path, *, title: str | None = None) -> Path:
    """The bilayer-coupling phase diagram: computed points ``[(v, Delta a, branch[, unstable]), ...]``
    (one per grid point: the branch of lowest energy; unstable ones drawn open) in the (v, Delta a)
    plane, over the exact limit lines of two spheres joined by a neck (budding outside, L_ves; a
    sphere inside, L_sto) and the Δa of the c0 = 0 SC prolates and oblates of revolution (dotted;
    between them the BC equilibria are not surfaces of revolution, docs/models.md)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    area_difference_references(ax)
    _plot_points(ax, points, MARKERS, COLORS)
    if points:  # the computed region, with the limit lines through it
        v, da = np.array([p[0] for p in points]), np.array([p[1] for p in points])
        ax.set_xlim(max(v.min() - 0.08, 0.0), 1.01)
        ax.set_ylim(min(da.min() - 0.05, 0.98), da.max() + 0.12)
    ax.set(xlabel="reduced volume v", ylabel="reduced area difference Delta a = M / (4 pi R0)",
           title=title or "bilayer-coupling phase diagram")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)
