"""Matplotlib charts (headless Agg backend): relaxation history."""

from __future__ import annotations

from pathlib import Path

__all__ = ["history_chart"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    return plt


def history_chart(history, path, *, title: str | None = None, e_reference: float | None = None) -> Path:
    """Energy, reduced volume and gradient norm per iteration of a relaxation, as a PNG.

    ``history`` is ``RelaxResult.history`` (or the lines of the CLI's ``.history.jsonl``).
    """
    from .io import atomic_path

    if not history:
        raise ValueError("history is empty: nothing to plot")
    plt = _pyplot()
    it = [h["iteration"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ax[0].plot(it, [h["e"] for h in history], lw=1.5)
    if e_reference is not None:
        ax[0].axhline(e_reference, color="k", ls="--", lw=1, label=f"reference {e_reference:g}")
        ax[0].legend()
    ax[0].set(xlabel="iteration", ylabel="e = W / (8 pi kappa_b)", title="bending energy")
    ax[1].plot(it, [h["reduced_volume"] for h in history], lw=1.5, color="tab:green")
    ax[1].set(xlabel="iteration", ylabel="reduced volume v", title="constraint")
    ax[2].semilogy(it, [max(h["gradient_norm"], 1e-300) for h in history], lw=1, color="tab:red")
    ax[2].set(xlabel="iteration", ylabel="dual norm of constrained gradient", title="stationarity")
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path
