"""Reading and writing meshes (VTU, VTK, PLY, OBJ, STL, OFF) through meshio.

Writes are atomic (temporary file in the target folder, then ``os.replace``) and never
overwrite the file a mesh was read from.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
import warnings
from glob import escape as glob_escape
from pathlib import Path

import meshio
import numpy as np

from .errors import MeshError
from .mesh import Mesh

__all__ = ["read", "write", "atomic_path", "write_text_atomic", "write_json", "write_jsonl", "json_safe", "file_sha256",
           "SUPPORTED_READ", "SUPPORTED_WRITE"]

SUPPORTED_READ = {".vtu": "vtu", ".vtk": "vtk", ".ply": "ply", ".obj": "obj", ".stl": "stl", ".off": "off"}
SUPPORTED_WRITE = {".vtu": "vtu", ".vtk": "vtk", ".ply": "ply", ".obj": "obj", ".stl": "stl", ".off": "off"}
_WITH_POINT_DATA = {"vtu", "vtk", "ply"}


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` (atomic on one
    file system), on any exception it is removed and ``path`` keeps its old content."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    end = path.suffix if suffix is None else suffix
    for stale in path.parent.glob(f".{glob_escape(path.name)}.*{glob_escape(end)}"):
        # left by a process killed mid-write (SIGKILL runs no cleanup): nobody else writes this path
        with contextlib.suppress(OSError):
            stale.unlink()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=end, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        # mkstemp makes 0600 files: keep the mode of the file being replaced, else the usual one
        mode = path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~_umask()
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        fh.write(text)
    return Path(path)


def json_safe(obj):
    """``obj`` with every non-finite float (NaN, inf) replaced by None, and NumPy scalars and
    arrays by Python numbers and lists: strict JSON, which bare NaN is not."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path, obj) -> Path:
    """Write ``obj`` as indented strict JSON atomically (NaN and inf become null)."""
    return write_text_atomic(path, json.dumps(json_safe(obj), indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_jsonl(path, records) -> Path:
    """Write one strict JSON object per line, atomically (NaN and inf become null)."""
    return write_text_atomic(path, "".join(json.dumps(json_safe(rec), allow_nan=False) + "\n" for rec in records))


def file_sha256(path) -> str:
    """SHA-256 of a file's bytes (hex), read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _format_of(path: Path, table: dict, verb: str) -> str:
    fmt = table.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(table))
        raise MeshError(f"cannot {verb} '{path}': unknown mesh format '{path.suffix or '(none)'}'; use one of {known}")
    return fmt


def _merge_identical_points(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge bit-identical points (STL stores a triangle soup)."""
    uniq, first, inv = np.unique(points, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # keep first-appearance order, so merged numbering is predictable
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return uniq[order], rank[inv.ravel()][faces]


def read(path, *, fix_orientation: bool = True) -> Mesh:
    """Read a closed triangle mesh and validate it.

    Parameters
    ----------
    path : str or path-like
        ``.vtu``, ``.vtk``, ``.ply``, ``.obj``, ``.stl`` or ``.off``. STL triangle soups are
        merged into an indexed mesh (bit-identical corners become one vertex); other
        formats keep their vertex numbering.
    fix_orientation : bool
        Passed to :class:`helfrich.Mesh`.

    Returns
    -------
    Mesh
        With ``mesh.source`` set to the resolved path, and ``mesh.point_data`` holding the
        file's point arrays.

    Raises
    ------
    MeshError
        Unknown format, unreadable file, no triangles, non-triangle cells, or any
        validation failure of :class:`helfrich.Mesh`.
    """
    path = Path(path)
    fmt = _format_of(path, SUPPORTED_READ, "read")
    if not path.is_file():
        raise MeshError(f"cannot read '{path}': no such file")
    chatter = io.StringIO()
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            warnings.simplefilter("ignore")  # meshio chatters about unknown fields
            m = meshio.read(path, file_format=fmt)
    # meshio raises many kinds, and calls sys.exit on some unreadable files: one clear message
    except (Exception, SystemExit) as exc:
        detail = str(exc) if not isinstance(exc, SystemExit) else chatter.getvalue().strip().replace("\n", " ")
        raise MeshError(f"cannot read '{path}' as {fmt.upper()}: {detail or type(exc).__name__}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    others = sorted({c.type for c in m.cells if c.type not in ("triangle", "vertex", "line")})
    if others:
        raise MeshError(
            f"'{path}' holds non-triangle surface cells ({', '.join(others)}); triangulate the mesh first"
        )
    if not tris:
        raise MeshError(f"'{path}' holds no triangles")
    faces = np.concatenate(tris).astype(np.int64)
    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim == 2 and points.shape[1] == 2:
        raise MeshError(f"'{path}' holds 2-D points; helfrich needs closed surfaces in 3-D")
    if fmt == "stl":
        points, faces = _merge_identical_points(points, faces)
    mesh = Mesh(points, faces, fix_orientation=fix_orientation)
    mesh.source = path.resolve()
    mesh.point_data = {k: np.asarray(v) for k, v in m.point_data.items()} if fmt != "stl" else {}
    return mesh


def write(path, mesh: Mesh, point_data: dict | None = None, cell_data: dict | None = None) -> Path:
    """Write ``mesh`` atomically, with optional per-vertex / per-face arrays.

    Parameters
    ----------
    path : str or path-like
        ``.vtu`` (recommended, keeps all data), ``.vtk``, ``.ply``, ``.obj``, ``.stl``, ``.off``.
    mesh : Mesh
    point_data : dict of str -> (n,) or (n, k) arrays, optional
        Kept in VTU, VTK and PLY; other formats cannot store it (a ``UserWarning`` says so).
    cell_data : dict of str -> (m,) or (m, k) arrays, optional
        Per-face arrays (VTU and VTK).

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    MeshError
        Unknown format, the target is the file the mesh was read from, or arrays of the
        wrong length.
    """
    path = Path(path)
    fmt = _format_of(path, SUPPORTED_WRITE, "write")
    src = getattr(mesh, "source", None)
    if src is not None and path.resolve() == Path(src):
        raise MeshError(f"refusing to overwrite the input mesh '{path}'; choose another output name")
    pdata, cdata = {}, {}
    for name, arr in (point_data or {}).items():
        a = np.asarray(arr, dtype=np.float64)
        if a.shape[0] != mesh.n_vertices:
            raise MeshError(f"point_data['{name}'] has {a.shape[0]} rows, mesh has {mesh.n_vertices} vertices")
        pdata[name] = a
    for name, arr in (cell_data or {}).items():
        a = np.asarray(arr, dtype=np.float64)
        if a.shape[0] != mesh.n_faces:
            raise MeshError(f"cell_data['{name}'] has {a.shape[0]} rows, mesh has {mesh.n_faces} faces")
        cdata[name] = [a]
    if (pdata and fmt not in _WITH_POINT_DATA) or (cdata and fmt not in ("vtu", "vtk")):
        warnings.warn(f"{fmt.upper()} cannot store the data arrays; they are not written to '{path}'", UserWarning, stacklevel=2)
        pdata = pdata if fmt in _WITH_POINT_DATA else {}
        cdata = cdata if fmt in ("vtu", "vtk") else {}
    out = meshio.Mesh(np.asarray(mesh.vertices), [("triangle", np.asarray(mesh.faces))], point_data=pdata, cell_data=cdata)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kwargs = {"binary": True} if fmt in ("ply", "stl", "vtk") else {}
        meshio.write(tmp, out, file_format=fmt, **kwargs)
    return path
