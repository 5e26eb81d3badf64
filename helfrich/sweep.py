"""Parameter studies: grids over reduced volume, H0, kappa_b and starting shape, run in
parallel on local processes or on a Dask cluster, durable and resumable.

Layout of a sweep folder::

    OUT/manifest.json                   parameters, versions, input hashes, status per point
    OUT/points/<point id>/summary.json  written last: its presence marks the point as done
    OUT/points/<point id>/mesh.vtu, history.jsonl

Points are grouped in *chains* (same shape, H0 and kappa_b); with ``continuation`` a chain
walks its reduced volumes from the largest down, each point starting from its neighbour's
converged shape. Each point is one task: the manifest is updated as every point finishes, and
independent chains run in parallel. A killed sweep loses at most the points in flight; a
rerun skips finished points (and retries failed ones with ``retry_failed``). A failing point
is recorded with its status and error and never stops the sweep.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import hashlib
import itertools
import json
import logging
import os
import platform
import signal
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from pathlib import Path

import numpy as np

from .allocator import keep_freed_memory_unless_disabled
from ._version import __version__
from .branches import classify_shape
from .charts import area_difference_chart, phase_diagram_chart
from .generators import branch_start
from .io import file_sha256, read, write, write_json, write_jsonl
from .optimize import relax, unresolved_edge
from .options import RelaxOptions
from .validate import finite_number

__all__ = ["sweep", "sweep_points", "sweep_report", "classify_shape", "SHAPES"]

logger = logging.getLogger(__name__)

SHAPES = ("sphere", "prolate", "oblate", "stomatocyte", "pear")
BRANCH_STARTS = ("prolate", "oblate", "stomatocyte", "pear")  # starts that name the branch their chain follows
# results: a saddle (an unstable equilibrium, kept when escape_saddles=False) is a point of its branch
DONE_STATUSES = ("converged", "saddle")
POINT_KEYS = ("shape", "H0", "kappa_b", "v", "da", "da0")  # da: Delta a (bilayer coupling), da0: the ADE's Delta a0
CHAIN_KEYS = ("shape", "H0", "kappa_b", "da", "da0")  # a chain walks v at fixed values of these
# Python runs a signal's handler in the main thread, but the kernel may deliver the signal to any
# thread (the executor's manager thread, a queue's feeder): then the main thread learns of it only
# when it next wakes. Waiting for a point without a timeout could hold a Ctrl-C or SIGTERM back
# for as long as the points in flight take (seen: a sweep still running 60 s after SIGINT).
WAIT_POLL_S = 0.5
RERUN_STATUSES = ("interrupted",)  # points stopped by a signal are not results: the next run redoes them


def _start_mesh(shape: str, v: float, resolution: int):
    return branch_start(shape, v, resolution) if shape in SHAPES else read(shape)  # else: a user mesh


POINT_FREE_OPTIONS = ("kappa_b", "H0", "reduced_volume", "progress_every", "checkpoint_every")
"""Options that do not enter a point's identity: set per point by the grid, or not changing results.
The reduced area differences join them only in sweeps that have them as an axis."""
AXIS_OPTIONS = {"da": "reduced_area_difference", "da0": "reduced_area_difference0"}
"""Grid axes that are options otherwise: point key -> option."""


def settings_digest(options: RelaxOptions, resolution: int, continuation: bool, inputs: dict | None = None,
                    axes=()) -> str:
    """Digest of every sweep-wide setting that changes a point's result: the relaxation options,
    the start resolution, continuation, the contents of mesh-file starts (``inputs``: path ->
    SHA-256) and the version. ``axes``: the point keys of :data:`AXIS_OPTIONS` this sweep has as
    grid axes (their option values are each point's, in its id)."""
    free = POINT_FREE_OPTIONS + tuple(AXIS_OPTIONS[a] for a in axes)
    settings = {k: v for k, v in options.to_dict().items() if k not in free}
    settings.update(resolution=resolution, continuation=continuation, version=__version__, inputs=inputs or {})
    return hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]


def point_id(shape: str, H0: float, kappa_b: float, v: float, settings: str = "", da: float | None = None,
             da0: float | None = None) -> str:
    """Folder name of a grid point: readable parameters and a digest that also covers the
    sweep's ``settings`` (:func:`settings_digest`), so other settings never reuse old points.
    ``da`` / ``da0``: the point's Delta a (bilayer coupling) or Delta a0 (ADE), if on a grid."""
    label = Path(shape).stem if shape not in SHAPES else shape
    extra = (f"|da={da!r}" if da is not None else "") + (f"|da0={da0!r}" if da0 is not None else "")
    digest = hashlib.sha1(f"{shape}|{H0!r}|{kappa_b!r}|{v!r}|{settings}{extra}".encode()).hexdigest()[:8]
    tail = (f"_da={da:g}" if da is not None else "") + (f"_da0={da0:g}" if da0 is not None else "")
    return f"{label}_H0={H0:g}_kb={kappa_b:g}_v={v:g}{tail}_{digest}"


def _load_summary(path: Path):
    """A point's summary, or None (with a warning naming the file) when it is truncated or empty:
    the point is then recomputed."""
    try:
        s = json.loads(path.read_text())
        if isinstance(s, dict) and "status" in s:
            return s
    except (OSError, ValueError):
        pass
    logger.warning("%s is damaged (truncated or empty): recomputing that point", path)
    return None


def point_options(options: RelaxOptions, point: dict) -> RelaxOptions:
    """The options of one grid point: the sweep's options with its kappa_b, H0, v and, on a
    Delta a (or Delta a0) axis, its reduced area difference."""
    grid = dict(kappa_b=point["kappa_b"], H0=point["H0"], reduced_volume=point["v"], progress_every=0)
    grid.update({option: point[key] for key, option in AXIS_OPTIONS.items() if point.get(key) is not None})
    return options.replace(**grid)


def _run_point(out_dir: str, p: dict, resolution: int, previous: str | None, options: RelaxOptions) -> dict:
    """Relax one grid point (a task on a worker) and write its folder; returns its record.

    ``previous`` is the mesh file of the chain neighbour to start from (continuation), or None
    for a generated start. A failing point is recorded with its error, never raised."""
    folder = Path(out_dir) / "points" / p["id"]
    t0, started = time.perf_counter(), time.time()
    try:
        start = read(previous) if previous is not None else _start_mesh(p["shape"], p["v"], resolution)
        r = relax(start, point_options(options, p))
        folder.mkdir(parents=True, exist_ok=True)
        write(folder / "mesh.vtu", r.mesh, point_data={"H": r.H})
        write_jsonl(folder / "history.jsonl", r.history)
        s = {"id": p["id"], "status": r.status, "message": r.message, "e": r.e, "e_check": r.e_check,
             "energy": r.energy, "reduced_volume": r.reduced_volume, "iterations": r.iterations,
             "warnings": r.warnings, "n_vertices": r.mesh.n_vertices, "warm_start": previous is not None,
             "branch": classify_shape(r.mesh, r.H), "reduced_area_difference": r.terms.reduced_area_difference,
             "multipliers": list(r.multipliers), "stability": r.stability_summary(), "escapes": r.escapes,
             "returned_iteration": r.returned_iteration, "polished_from": r.polished_from,
             "drift_control_from": r.drift_control_from, "quality": r.quality,
             "faceted": unresolved_edge(r.quality)}
    except Exception as exc:  # a failing point is recorded, never fatal for the sweep
        folder.mkdir(parents=True, exist_ok=True)
        s = {"id": p["id"], "status": "error", "message": f"{type(exc).__name__}: {exc}",
             "traceback": traceback.format_exc()}
    s.update({k: p.get(k) for k in POINT_KEYS})
    s.update({"wall_time_s": time.perf_counter() - t0, "started": started, "finished": time.time(),
              "version": __version__, "host": platform.node()})
    write_json(folder / "summary.json", s)  # last: marks the point as done
    # as the point finishes (local workers log to the parent's output; Dask keeps worker logs)
    logger.info("  %s", _point_line(s))
    return s


def _point_line(s: dict) -> str:
    return f"{s['id']}: {s['status']}" + (f", e = {s['e']:.4f}" if "e" in s else f" ({s['message']})")


def sweep_points(reduced_volumes, H0s=(0.0,), kappa_bs=(1.0,), shapes=("prolate", "oblate"), settings: str = "",
                 area_differences=(None,), area_differences0=(None,)) -> list:
    """The grid as a list of point dicts (shape, H0, kappa_b, v, da, da0, id), chains in order."""
    pts = []
    for shape, H0, kb, da, da0 in itertools.product(shapes, H0s, kappa_bs, area_differences, area_differences0):
        da = None if da is None else float(da)
        da0 = None if da0 is None else float(da0)
        for v in sorted(reduced_volumes, reverse=True):
            pts.append({"shape": shape, "H0": float(H0), "kappa_b": float(kb), "v": float(v), "da": da, "da0": da0,
                        "id": point_id(shape, float(H0), float(kb), float(v), settings, da, da0)})
    return pts


def _validate(reduced_volumes, H0s, kappa_bs, shapes, area_differences, area_differences0, options):
    for name, axis in (("reduced area differences", area_differences), ("reduced area differences0", area_differences0)):
        if not axis:
            raise ValueError(f"give at least one of the {name}, or leave that axis out")
        for x in axis:
            if x is not None:
                finite_number(name, x)
    if any(x is not None for x in area_differences0) and options.ade_modulus <= 0:
        raise ValueError("a Delta a0 axis needs the ADE term: give ade_modulus > 0 in the options")
    if not reduced_volumes:
        raise ValueError("give at least one reduced volume")
    for v in reduced_volumes:
        if not finite_number("reduced volume", v, positive=True) < 1:
            raise ValueError(f"reduced volumes must be in (0, 1) (1 is the round sphere, which a mesh cannot reach), "
                             f"got {v!r}")
    for kb in kappa_bs:
        finite_number("kappa_b", kb, positive=True)
    for h in H0s:
        finite_number("H0", h)
    for s in shapes:
        if s not in SHAPES and not Path(s).is_file():
            raise ValueError(f"shape {s!r} is neither one of {', '.join(SHAPES)} nor a mesh file")


def _worker_setup() -> None:
    """In each local worker: leave Ctrl-C to the parent (which stops the workers itself, without
    a traceback from each), reuse freed memory (:func:`helfrich.keep_freed_memory`, unless
    ``HELFRICH_KEEP_FREED_MEMORY=0``), and on Linux die with the parent, so that a killed sweep
    (even by SIGKILL) does not leave workers computing for minutes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a forked worker inherits the parent's SIGTERM handler, which raises inside the task: the
    # executor would report that as the task's exception and the worker would carry on
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    keep_freed_memory_unless_disabled()  # a worker is a batch process of ours (helfrich.allocator)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


class _LocalPool:
    """Local processes with the interface the sweep needs (submit, wait_any, close, abort)."""

    def __init__(self, workers):
        self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_setup)

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def wait_any(self, futures):
        """(finished, still running): returns as soon as one task has finished, waking every
        WAIT_POLL_S so that a signal can stop the sweep (see there)."""
        while True:
            done, pending = futures_wait(futures, timeout=WAIT_POLL_S, return_when=FIRST_COMPLETED)
            if done:
                return done, pending

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)

    def abort(self):
        """Stop now: the points in flight are lost (their summaries are not written, so the next
        run redoes them)."""
        for proc in list(getattr(self.pool, "_processes", {}).values()):  # no public API before 3.14
            with contextlib.suppress(OSError):
                proc.terminate()
        self.pool.shutdown(wait=False, cancel_futures=True)
        # let the executor's manager thread finish closing its wake-up pipe: at exit, Python's
        # hook writes to that pipe, and racing the close it printed "Exception ignored ...
        # OSError: Bad file descriptor" after the one-line message (seen in a loaded test run)
        manager = getattr(self.pool, "_executor_manager_thread", None)
        if manager is not None:
            manager.join(timeout=10.0)


class _DaskPool:
    def __init__(self, scheduler):
        try:
            from distributed import Client
        except ImportError:
            raise ImportError("the Dask path needs dask.distributed: pip install 'helfrich[dask]'") from None
        self.client = scheduler if hasattr(scheduler, "submit") else Client(scheduler)
        self.own = not hasattr(scheduler, "submit")

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)

    def wait_any(self, futures):
        import asyncio

        from distributed import wait

        while True:  # woken every WAIT_POLL_S, as the local pool
            try:
                done, pending = wait(list(futures), timeout=WAIT_POLL_S, return_when="FIRST_COMPLETED")
            except (TimeoutError, asyncio.TimeoutError):  # one class from Python 3.11 on
                continue
            return done, pending

    def close(self):
        if self.own:
            self.client.close()

    def abort(self):
        self.close()


def _write_manifest(out: Path, meta: dict, records: dict) -> None:
    status = {pid: {k: r.get(k) for k in ("status", "e", "reduced_volume", "reduced_area_difference", "message")
                    + POINT_KEYS}
              for pid, r in records.items()}
    counts = {}
    for r in records.values():
        counts[r.get("status", "pending")] = counts.get(r.get("status", "pending"), 0) + 1
    write_json(out / "manifest.json", {**meta, "points": status, "counts": counts})


def sweep(out_dir, reduced_volumes, *, H0s=(0.0,), kappa_bs=(1.0,), shapes=("prolate", "oblate"), resolution: int = 3,
          area_differences=(None,), area_differences0=(None,), continuation: bool = True, workers: int | None = None,
          scheduler=None, retry_failed: bool = False, options: RelaxOptions | dict | None = None, **changes) -> dict:
    """Run (or resume) a sweep; returns {point id: summary dict}.

    Parameters
    ----------
    out_dir : path
        Sweep folder (created; an existing one is resumed).
    reduced_volumes, H0s, kappa_bs : sequences of float
        Grid values (H0 in 1/length of a unit-radius start; kappa_b > 0).
    shapes : sequence of {"sphere", "prolate", "oblate"} or mesh paths
        Initial shape families.
    resolution : int
        Icosphere level of the generated starts (3: 642 vertices).
    area_differences : sequence of float, optional
        A grid axis of reduced area differences Delta a held exactly (the bilayer-coupling
        model); default: free.
    area_differences0 : sequence of float, optional
        A grid axis of the ADE term's Delta a0 (needs ``ade_modulus`` > 0 in the options).
    continuation : bool
        Warm-start every point from its chain neighbour (next larger v).
    workers : int, optional
        Local processes (default: CPU count). Ignored with ``scheduler``.
    scheduler : str or distributed.Client, optional
        Dask scheduler address (``tcp://host:8786``) or client: the same tasks run there.
    retry_failed : bool
        Rerun points whose recorded status is not a result (``converged`` or ``saddle``).
    options : RelaxOptions or dict, optional
        Relaxation options of every point (kappa_b, H0 and the reduced volume come from the grid).
        Every point records its stability (``"stability"`` in its summary). By default a point at
        a saddle steps off it, usually onto another branch (its ``branch`` says which); with
        ``escape_saddles=False`` the chains follow their branches through unstable stretches and
        record those points as ``saddle``, drawn open in the phase diagram.
    **changes
        Options given directly (max_iter, gtol, method, ...), as in :func:`helfrich.relax`.

    Progress is logged (logger ``helfrich.sweep``, level INFO).
    """
    reduced_volumes, H0s, kappa_bs, shapes = list(reduced_volumes), list(H0s), list(kappa_bs), list(shapes)
    area_differences, area_differences0 = list(area_differences), list(area_differences0)
    options = RelaxOptions.coerce(options, **changes)
    _validate(reduced_volumes, H0s, kappa_bs, shapes, area_differences, area_differences0, options)
    inputs = {s: file_sha256(s) for s in shapes if s not in SHAPES}  # mesh-file starts, read once
    axes = [a for a, values in (("da", area_differences), ("da0", area_differences0)) if values != [None]]
    settings = settings_digest(options, resolution, continuation, inputs, axes)
    pts = sweep_points(reduced_volumes, H0s, kappa_bs, shapes, settings, area_differences, area_differences0)
    for p in pts:  # conflicting options (a fixed volume, ...) fail here, not in every worker
        point_options(options, p)
    out = Path(out_dir)
    (out / "points").mkdir(parents=True, exist_ok=True)
    with SweepLock(out):
        grid = {"reduced_volumes": reduced_volumes, "H0s": H0s, "kappa_bs": kappa_bs, "shapes": shapes,
                "area_differences": area_differences, "area_differences0": area_differences0}
        return _sweep_locked(out, pts, settings, inputs, grid, resolution, continuation, workers, scheduler,
                             retry_failed, options)


UPWARD = ("oblate", "stomatocyte")
"""Families stable at low v (the discocyte below about 0.65, the cup below 0.59): their chains walk
v upwards from there, so that continuation carries a shape of the family into the range where it
is metastable, instead of carrying a near-sphere, which slides onto the prolate branch."""


def _chain_order(points: list) -> list:
    """A chain's points in the order continuation walks them: decreasing v from the sphere for
    prolates, pears and user meshes; increasing v for the UPWARD families."""
    return sorted(points, key=lambda p: p["v"] if p["shape"] in UPWARD else -p["v"])


class _Chain:
    """One continuation chain, seen from the parent: which point runs next, and from which mesh.

    The chain's points run one task at a time (each warm-starts from its neighbour's converged
    mesh file), so the parent learns every point as it finishes, and independent chains (other
    shapes, H0 or kappa_b) run in parallel."""

    def __init__(self, out: Path, points: list, continuation: bool):
        self.out, self.points, self.continuation = out, points, continuation
        self.index, self.previous = 0, None

    def finished(self, record: dict) -> None:
        """Take a point's record (a finished task's or an earlier run's) and move past it. A point
        that left its chain's branch (an oblate start that ended prolate) is not carried on: the
        next point starts afresh from its own generated start."""
        mesh = self.out / "points" / record["id"] / "mesh.vtu"
        left = record.get("shape") in BRANCH_STARTS and record.get("branch") not in (None, record["shape"])
        if self.continuation and record["status"] in DONE_STATUSES and mesh.exists() and not left:
            self.previous = str(mesh)
        elif left:
            self.previous = None
        self.index += 1

    def next_point(self, records: dict) -> dict | None:
        """The first point without a record (skipping those done in an earlier run), or None."""
        while self.index < len(self.points) and self.points[self.index]["id"] in records:
            self.finished(records[self.points[self.index]["id"]])
        return self.points[self.index] if self.index < len(self.points) else None


def _sweep_locked(out, pts, settings, inputs, grid, resolution, continuation, workers, scheduler, retry_failed,
                  options) -> dict:
    records = {}
    for p in pts:
        f = out / "points" / p["id"] / "summary.json"
        s = _load_summary(f) if f.exists() else None
        if s is None or s["status"] in RERUN_STATUSES or (retry_failed and s["status"] not in DONE_STATUSES):
            continue
        records[p["id"]] = s
    meta = {"version": __version__, "numpy": np.__version__, "python": platform.python_version(),
            "parameters": {**grid, "resolution": resolution, "continuation": continuation, "relax": options.to_dict(),
                           "settings_digest": settings},
            "input_sha256": inputs, "backend": "dask" if scheduler is not None else "processes"}
    _write_manifest(out, meta, records)
    groups = {}
    for p in pts:
        groups.setdefault(tuple(p[k] for k in CHAIN_KEYS) if continuation else p["id"], []).append(p)
    chains = [_Chain(out, _chain_order(c), continuation) for c in groups.values()]
    n_run = sum(1 for p in pts if p["id"] not in records)
    logger.info("sweep %s: %d points, %d done, %d to run in %d chain(s)", out, len(pts), len(records), n_run,
                sum(1 for c in chains if c.next_point(records) is not None))
    if not n_run:
        return records
    pool = _DaskPool(scheduler) if scheduler is not None else _LocalPool(workers or os.cpu_count())
    running = {}  # future -> chain

    def submit_next(chain):
        p = chain.next_point(records)
        if p is not None:
            running[pool.submit(_run_point, str(out), p, resolution, chain.previous, options)] = chain

    try:
        for chain in chains:
            submit_next(chain)
        while running:
            done, _ = pool.wait_any(running)
            for fut in done:
                chain = running.pop(fut)
                s = fut.result()
                records[s["id"]] = s
                # local workers already said it as the point finished; a Dask worker's log is its own
                logger.log(logging.INFO if scheduler is not None else logging.DEBUG, "  %s", _point_line(s))
                chain.finished(s)
                # after every finished point, even when two finish in the same wait
                _write_manifest(out, meta, records)
                submit_next(chain)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop the workers instead of waiting for them
        pool.abort()
        _write_manifest(out, meta, records)
        raise
    pool.close()
    return records


class SweepLock:
    """Exclusive use of a sweep folder: ``OUT/.lock`` holds the owner's host and pid. A lock of a
    process that no longer runs (on this host) is taken over; a live one is an error."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / ".lock"

    def __enter__(self):
        me = f"{platform.node()} {os.getpid()}"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self.path.read_text().split() if self.path.exists() else []
                host, pid = (owner + ["?", "0"])[:2]
                alive = host != platform.node() or _running(int(pid) if pid.isdigit() else 0)
                if alive:
                    raise ValueError(f"another sweep (pid {pid} on {host}) is writing '{self.path.parent}'; wait for "
                                     f"it, or delete {self.path} if that process is gone") from None
                self.path.unlink(missing_ok=True)  # stale: its owner died
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
            return self
        raise ValueError(f"could not lock '{self.path.parent}'")

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
        return False


def _running(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _grid_key(r: dict) -> tuple:
    """The grid point of a record, whichever start reached it: (v, H0, kappa_b, Delta a, Delta a0)."""
    return (r["v"], r["H0"], r["kappa_b"], r.get("da"), r.get("da0"))


def ground_states(records) -> dict:
    """{grid point (v, H0, kappa_b, Delta a, Delta a0): the record of lowest e} over the stable
    converged records of a sweep (one per grid point, whichever start reached it): a saddle is
    never a ground state, nor a faceted result (a crease or cone the mesh does not resolve,
    whose discrete energy is too low)."""
    best = {}
    for r in records:
        if _unstable(r) or r.get("faceted"):
            continue
        key = _grid_key(r)
        if key not in best or r["e"] < best[key]["e"]:
            best[key] = r
    return best


def unreached_branches(records) -> dict:
    """{start shape: {branch found: [v, ...]}} for the starts named after a branch (prolate,
    oblate, stomatocyte, pear) whose finished points ended on another branch; empty when every start
    kept its branch."""
    missed = {}
    for r in records:
        shape = r["shape"]
        if shape in BRANCH_STARTS and r["status"] in DONE_STATUSES and r.get("branch") not in (None, shape):
            missed.setdefault(shape, {}).setdefault(r["branch"], []).append(r["v"])
    return {s: {b: sorted(v, reverse=True) for b, v in found.items()} for s, found in missed.items()}


def _faceted_lines(records) -> list:
    """One line per start whose finished points are faceted: excluded from the ground states."""
    faceted = {}
    for r in records:
        if r.get("faceted") and r["status"] in DONE_STATUSES:
            where = f"v = {r['v']:g}" + "".join(f", {k} = {r[k]:g}" for k in ("da", "da0") if r.get(k) is not None)
            faceted.setdefault(Path(r["shape"]).stem, []).append(where)
    return [f"faceted (an unresolved crease or cone), not a ground state: {shape} start at {'; '.join(where)}"
            for shape, where in sorted(faceted.items())]


def _unreached_lines(records) -> list:
    return [f"requested branch {shape} not reached at v = {', '.join(f'{v:g}' for v in vs)} (found {branch})"
            for shape, found in sorted(unreached_branches(records).items()) for branch, vs in found.items()]


def _ground_state_table(rows, axes, names) -> str:
    """Markdown: per grid point, the lowest-energy stable branch found, the next branch and its gap
    in e, and any unfinished run below it (a converged state can be a saddle)."""
    done = [r for r in rows if r["status"] in DONE_STATUSES]
    several_h0 = len({r["H0"] for r in rows}) > 1 or len({r["kappa_b"] for r in rows}) > 1
    head = "| v | " + ("H0 | kappa_b | " if several_h0 else "") + "".join(f"{names[k]} | " for k in axes)
    table = ("\n" + head + "lowest-energy branch | e | next branch, gap in e | lower, not converged |\n"
             + "|---|" + ("---|---|" if several_h0 else "") + "---|" * len(axes) + "---|---|---|---|\n")
    for key, best in sorted(ground_states(done).items(), key=lambda kv: (kv[0][1], kv[0][2], -kv[0][0], kv[0][3:])):
        here = [r for r in rows if _grid_key(r) == key and "e" in r]
        others = sorted((r for r in here if r["status"] in DONE_STATUSES and r["branch"] != best["branch"]
                         and not r.get("faceted")), key=lambda r: r["e"])
        gap = f"{others[0]['branch']}, {others[0]['e'] - best['e']:+.4f}" if others else "—"
        lower = sorted((r for r in here if r["status"] not in DONE_STATUSES and r["e"] < best["e"]), key=lambda r: r["e"])
        low = f"{lower[0]['branch']} {lower[0]['e']:.4f} ({lower[0]['status']})" if lower else "—"
        table += (f"| {key[0]:g} | " + (f"{key[1]:g} | {key[2]:g} | " if several_h0 else "")
                  + "".join(f"{best[k]:g} | " for k in axes) + f"{best['branch']} | {best['e']:.4f} | {gap} | {low} |\n")
    return table


def sweep_report(out_dir, chart: str | None = None) -> str:
    """Markdown table of a sweep folder, then per grid point the lowest-energy branch found and
    its gap to the next, and the requested branches that were not reached (and a phase-diagram
    PNG with Seifert's branches, which needs the ``viz`` extra)."""
    out = Path(out_dir)
    rows = [json.loads(f.read_text()) for f in sorted((out / "points").glob("*/summary.json"))]
    if not rows:
        raise ValueError(f"no finished points in '{out}'")
    def key(r):
        return (r["shape"], r["H0"], r["kappa_b"], r.get("da") or 0.0, r.get("da0") or 0.0, -r["v"])

    rows.sort(key=key)
    axes = [k for k in ("da", "da0") if any(r.get(k) is not None for r in rows)]  # only the axes this sweep has
    names = {"da": "Delta a", "da0": "Delta a0"}
    lines = ["| start | H0 | kappa_b | v | " + "".join(f"{names[k]} | " for k in axes)
             + "status | stability | branch found | e | e_check | Delta a found | iterations |",
             "|---|---|---|---|" + "---|" * len(axes) + "---|---|---|---|---|---|---|"]
    for r in rows:
        e = f"{r['e']:.4f}" if "e" in r else "—"
        ec = f"{r['e_check']:.4f}" if "e_check" in r else "—"
        da = f"{r['reduced_area_difference']:.4f}" if r.get("reduced_area_difference") is not None else "—"
        lines.append(f"| {Path(r['shape']).stem} | {r['H0']:g} | {r['kappa_b']:g} | {r['v']:g} | "
                     + "".join(f"{r[k]:g} | " for k in axes)
                     + f"{r['status']} | {_stability_label(r)} | {r.get('branch', '—')} | {e} | {ec} | {da} | "
                     f"{r.get('iterations', '—')} |")
    table = "\n".join(lines) + "\n" + _ground_state_table(rows, axes, names)
    notes = _unreached_lines(rows) + _faceted_lines(rows)
    if notes:
        table += "\n" + "\n".join(notes) + "\n"
    if chart:
        # equilibria, stable or not: a saddle (unstable, drawn open) is a point of the diagram too
        done = [r for r in rows if r["status"] in DONE_STATUSES]
        if any(r.get("da") is not None for r in done):  # a bilayer-coupling sweep: the (v, Delta a) plane
            area_difference_chart([(r["v"], r["da"], r["branch"], _unstable(r)) for r in ground_states(done).values()], chart,
                                  title=f"sweep {out.name}: lowest-energy branch found")
        else:  # e against v over Seifert's branches (c0 = 0)
            pts = [(r["v"], r["e"], r["branch"], _unstable(r), bool(r.get("faceted"))) for r in done
                   if r["H0"] == 0 and r.get("da0") is None]
            if pts:
                phase_diagram_chart(pts, chart, title=f"sweep {out.name}", notes=notes)
    return table


def _unstable(r: dict) -> bool:
    """A point whose second-order check found a negative eigenvalue (a saddle)."""
    st = r.get("stability") or {}
    return r.get("status") == "saddle" or bool(st.get("checked") and st.get("n_negative"))


def _stability_label(r: dict) -> str:
    st = r.get("stability")
    if not st or not st.get("checked"):
        return "—"
    return f"unstable ({st['n_negative']})" if st.get("n_negative") else "stable"
