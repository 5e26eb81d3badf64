"""Off-screen pictures of meshes with PyVista, safe on machines without a display.

A missing GL stack makes VTK *segfault* rather than raise (measured on bare Debian with the
PyPI wheels), so every render runs in a child process with a timeout: the caller's process
never crashes or hangs. Window systems are tried in order: VTK's default (X if a display
exists), EGL, OSMesa; the first that works is remembered for the session.

Minimal system packages (Debian/Ubuntu): ``libegl1 libgl1-mesa-dri`` (EGL) or ``libosmesa6``
(OSMesa), or run under ``xvfb-run``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .curvature import mean_curvature
from .errors import HelfrichError
from .io import atomic_path

__all__ = ["RenderError", "render_backend", "snapshot", "SCALARS", "VIEWS"]

WINDOWS = (None, "vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow")
SCALARS = ("mean_curvature", "H_minus_H0", "none")
VIEWS = ("iso", "top", "side", "end")
_BACKEND: dict = {}

INSTALL_HINT = (
    "no working off-screen OpenGL: install the GL libraries (Debian/Ubuntu: "
    "'apt-get install libegl1 libgl1-mesa-dri' for EGL, or 'libosmesa6' for OSMesa), "
    "or run under 'xvfb-run -a'"
)


VIZ_HINT = "snapshots need pyvista: pip install 'helfrich[viz]'"


class RenderError(HelfrichError, RuntimeError):
    """Rendering is impossible on this machine; the message says what to install."""


_PROBE = """
import pyvista as pv
p = pv.Plotter(off_screen=True, window_size=(64, 48))
p.add_mesh(pv.Sphere())
img = p.screenshot(return_img=True)
p.close()
assert img.shape[0] == 48 and img.std() > 0
print("ok")
"""


def _env_for(window):
    env = dict(os.environ)
    if window is not None:
        env["VTK_DEFAULT_OPENGL_WINDOW"] = window
    return env


def render_backend(timeout: float = 60.0):
    """The window class that renders here (None = VTK's default), probed once in child
    processes. Raises :class:`RenderError` with an install hint if none works."""
    if "window" in _BACKEND:
        return _BACKEND["window"]
    try:
        import pyvista  # noqa: F401
    except ImportError:
        raise RenderError(VIZ_HINT) from None
    tried = []
    candidates = WINDOWS if os.environ.get("DISPLAY") else WINDOWS[1:] + (None,)
    for window in candidates:
        try:
            out = subprocess.run([sys.executable, "-c", _PROBE], env=_env_for(window), capture_output=True,
                                 text=True, timeout=timeout)
            ok = out.returncode == 0 and "ok" in out.stdout
            tried.append(f"{window or 'default'}: exit {out.returncode}")
        except subprocess.TimeoutExpired:
            ok = False
            tried.append(f"{window or 'default'}: timed out")
        if ok:
            _BACKEND["window"] = window
            return window
    raise RenderError(f"{INSTALL_HINT} (tried {'; '.join(tried)})")


_RENDER = r"""
import json, sys
import numpy as np
import pyvista as pv
job = json.load(open(sys.argv[1]))
data = np.load(job["arrays"])
V, F = data["vertices"], data["faces"]
faces = np.hstack([np.full((F.shape[0], 1), 3), F]).ravel()
mesh = pv.PolyData(V, faces)
views = job["views"]
cols = len(views)
w, h = job["window_size"]
p = pv.Plotter(off_screen=True, shape=(1, cols), window_size=(w * cols, h), border=False)
p.set_background("white")
# principal axes: look along the shortest axis ("top"), the middle one ("side"), or in between
X = V - V.mean(axis=0)
evals, evecs = np.linalg.eigh(X.T @ X)
# eigenvector signs are arbitrary: make each one's largest component positive so views are reproducible
evecs *= np.sign(evecs[np.abs(evecs).argmax(axis=0), np.arange(3)])
short, mid, long_ = evecs[:, 0], evecs[:, 1], evecs[:, 2]
dirs = {"top": (short, mid), "side": (mid, short), "end": (long_, short),
        "iso": ((short + mid + 0.6 * long_) / np.linalg.norm(short + mid + 0.6 * long_), short)}
centroids = V[F].mean(axis=1) - V.mean(axis=0)
for k, view in enumerate(views):
    p.subplot(0, k)
    kw = dict(show_edges=job["show_edges"], edge_color="#404040", line_width=0.5, smooth_shading=True)
    d, up = dirs[view]
    shown = mesh
    if job["cut_open"]:  # the half facing the camera removed: the inside shows through the cut
        keep = F[centroids @ np.asarray(d) <= 0]
        shown = pv.PolyData(V, np.hstack([np.full((keep.shape[0], 1), 3), keep]).ravel())
    if "scalars" in data.files:
        shown.point_data[job["label"]] = data["scalars"]
        p.add_mesh(shown, scalars=job["label"], cmap=job["cmap"], clim=job["clim"],
                   scalar_bar_args={"title": job["label"] + "\n", "color": "black", "vertical": True,
                                    "position_x": 0.86, "position_y": 0.2, "height": 0.6, "width": 0.06,
                                    "title_font_size": 20, "label_font_size": 16, "n_labels": 5, "fmt": "%.2f"},
                   **kw)
    else:
        p.add_mesh(shown, color="#d8c8a8", **kw)
    c = V.mean(axis=0)
    r = np.linalg.norm(X, axis=1).max()
    p.camera.focal_point = c
    p.camera.position = c + 4.0 * r * np.asarray(d)
    p.camera.up = up
    p.reset_camera()
    if job["title"] and k == 0:
        p.add_text(job["title"], font_size=12, color="black")
p.screenshot(job["path"])
p.close()
print("ok")
"""


def snapshot(mesh, path, scalars="mean_curvature", *, views=("iso",), window_size=(1280, 960), show_edges=False,
             cmap="coolwarm", clim=None, title=None, H0: float = 0.0, timeout: float = 120.0,
             label: str | None = None, cut_open: bool = False) -> Path:
    """Render ``mesh`` off-screen to a PNG.

    Parameters
    ----------
    mesh : Mesh
    path : path-like
        PNG to write (atomically).
    scalars : {"mean_curvature", "H_minus_H0", "none"} or (n,) array
        Field to colour by, with a labelled colour bar. "mean_curvature" uses the default
        estimator (H = 1/R > 0 on a sphere).
    views : sequence of {"iso", "top", "side", "end"}
        One panel per view; cameras follow the mesh's principal axes ("top" looks along the
        shortest axis).
    window_size : (width, height) per panel, at least 1024 x 768 by default.
    show_edges, cmap, clim, title
        Rendering options; ``clim`` defaults to a symmetric range for signed fields.
    label : str, optional
        Colour-bar title (default "H", "H - H0" or "value" for an array).
    cut_open : bool
        Remove, in each view, the faces on the camera's side of the plane through the centroid
        that faces it, so that the inside shows: a stomatocyte's invagination and neck, a bud's
        neck.

    Raises
    ------
    RenderError
        When no off-screen OpenGL works here (the message names the packages to install), or
        the render failed or timed out. The caller's process is never affected.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"snapshot writes PNG files; got '{path.name}'")
    bad = [v for v in views if v not in VIEWS]
    if bad or not views:
        raise ValueError(f"unknown view(s) {bad}; use 'iso', 'top', 'side' or 'end'")
    label = None
    if isinstance(scalars, str):
        if scalars not in SCALARS:
            raise ValueError(f"scalars must be one of {', '.join(SCALARS)} or an (n,) array, got {scalars!r}")
        if scalars == "none":
            values = None
        else:
            values = mean_curvature(mesh) - (H0 if scalars == "H_minus_H0" else 0.0)
            label = label or ("H" if scalars == "mean_curvature" else "H - H0")
    else:
        values = np.asarray(scalars, dtype=float)
        if values.shape != (mesh.n_vertices,):
            raise ValueError(f"scalars array must have shape ({mesh.n_vertices},), got {values.shape}")
        label = label or "value"
    if values is not None and clim is None:
        lo, hi = float(np.percentile(values, 1)), float(np.percentile(values, 99))
        clim = [lo, hi] if lo > 0 or hi < 0 else [-max(-lo, hi), max(-lo, hi)]
    window = render_backend()
    with tempfile.TemporaryDirectory() as tmpdir, atomic_path(path) as tmp_png:
        arrays = Path(tmpdir) / "mesh.npz"
        payload = {"vertices": np.asarray(mesh.vertices), "faces": np.asarray(mesh.faces)}
        if values is not None:
            payload["scalars"] = values
        np.savez(arrays, **payload)
        job = Path(tmpdir) / "job.json"
        job.write_text(json.dumps({"arrays": str(arrays), "path": tmp_png, "views": list(views),
                                   "window_size": list(window_size), "show_edges": bool(show_edges), "cmap": cmap,
                                   "clim": clim, "title": title, "label": label or "H",
                                   "cut_open": bool(cut_open)}))
        try:
            out = subprocess.run([sys.executable, "-c", _RENDER, str(job)], env=_env_for(window),
                                 capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RenderError(f"rendering timed out after {timeout:g} s") from None
        if out.returncode != 0 or "ok" not in out.stdout:
            tail = (out.stderr.strip().splitlines() or ["(no message)"])[-1]
            raise RenderError(f"rendering failed (exit {out.returncode}): {tail}")
    return path
