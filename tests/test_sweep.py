"""Parameter sweeps: local processes and a real dask.distributed LocalCluster, one code path."""

import json
import logging
import os
from pathlib import Path

import numpy as np
import pytest

import helfrich
from helfrich import sweep as S
from helfrich.cli import sweep as sweep_cli
from helfrich.reference_data import SEIFERT_OBLATE, SEIFERT_PROLATE

V = [0.9, 0.8, 0.7]


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    recs = S.sweep(out, V, shapes=("prolate", "oblate"), resolution=2, workers=2)
    return out, recs


def test_six_points_with_continuation(done):
    out, recs = done
    assert len(recs) == 6 and all(r["status"] == "converged" for r in recs.values())
    m = json.loads((out / "manifest.json").read_text())
    assert m["counts"] == {"converged": 6} and m["parameters"]["reduced_volumes"] == V
    assert m["version"] == helfrich.__version__
    warm = {(r["shape"], r["v"]): r["warm_start"] for r in recs.values()}
    assert warm[("prolate", 0.9)] is False and warm[("prolate", 0.8)] is True  # chain: from the larger v
    assert warm[("oblate", 0.7)] is False and warm[("oblate", 0.8)] is True  # oblates: upwards from the smaller
    for r in recs.values():
        assert abs(r["reduced_volume"] - r["v"]) < 1e-8
        assert (out / "points" / r["id"] / "mesh.vtu").exists()


def _branch_and_energy(recs, shape):
    """Every point of the chain stays on the branch of its start, at its energy: coarse
    162-vertex meshes are within 2.5 % of Seifert's values."""
    ref = {"prolate": SEIFERT_PROLATE, "oblate": SEIFERT_OBLATE}[shape]
    for r in (r for r in recs.values() if r["shape"] == shape):
        assert r["branch"] == shape, (r["id"], r["branch"], r["e"])
        assert abs(r["e"] / ref[r["v"]] - 1) < 0.025, (r["id"], r["e"])


def test_prolate_chain_on_its_branch(done):
    _branch_and_energy(done[1], "prolate")


def test_oblate_chain_on_its_branch(done):
    """The oblate chain walks v upwards from its lowest point, which stays oblate. Where the
    oblate is unstable in the spontaneous-curvature model (v = 0.8 is a saddle: a pair of negative
    eigenvalues at 642 vertices) descent leaves it for the prolate, the ground state;
    each point is then on one of the two branches at that branch's energy."""
    recs = [r for r in done[1].values() if r["shape"] == "oblate"]
    assert min(recs, key=lambda r: r["v"])["branch"] == "oblate"
    for branch in ("oblate", "prolate"):
        _branch_and_energy({r["id"]: {**r, "shape": branch} for r in recs if r["branch"] == branch}, branch)
    assert {r["branch"] for r in recs} <= {"oblate", "prolate"}


def test_rerun_skips_finished_points(done):
    out, _ = done
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("points/*/summary.json")}
    S.sweep(out, V, shapes=("prolate", "oblate"), resolution=2, workers=2)
    assert {p: p.stat().st_mtime_ns for p in out.glob("points/*/summary.json")} == stamps


def test_killed_sweep_loses_only_points_in_flight(done, tmp_path, caplog):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    lost = next(out.glob("points/prolate*v=0.7*/summary.json"))
    lost.unlink()  # as if the worker died before writing it
    with caplog.at_level(logging.INFO, logger="helfrich.sweep"):
        S.sweep(out, V, shapes=("prolate", "oblate"), resolution=2, workers=2)
    assert "5 done, 1 to run" in caplog.records[0].getMessage() and lost.exists()


def test_failing_point_is_recorded_and_retried(tmp_path, caplog):
    import meshio

    ico = helfrich.icosphere(1)
    bad = tmp_path / "open.vtu"
    meshio.write(bad, meshio.Mesh(ico.vertices, [("triangle", ico.faces[1:])]))
    out = tmp_path / "s"
    recs = S.sweep(out, [0.9], shapes=("prolate", str(bad)), resolution=1, workers=2)
    status = {r["shape"]: r for r in recs.values()}
    assert status["prolate"]["status"] == "converged"
    assert status[str(bad)]["status"] == "error" and "mesh is open" in status[str(bad)]["message"]
    assert json.loads((out / "manifest.json").read_text())["counts"] == {"converged": 1, "error": 1}
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="helfrich.sweep"):
        S.sweep(out, [0.9], shapes=("prolate", str(bad)), resolution=1, workers=1, retry_failed=True)
    assert "1 done, 1 to run" in caplog.records[0].getMessage()


def test_dask_local_cluster_same_results(done, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) >= 2
        recs = S.sweep(tmp_path / "d", V, shapes=("prolate", "oblate"), resolution=2, scheduler=client)
    local = done[1]
    assert set(recs) == set(local)
    for pid, r in recs.items():
        assert r["e"] == pytest.approx(local[pid]["e"], rel=1e-9)
    assert json.loads((tmp_path / "d" / "manifest.json").read_text())["backend"] == "dask"


def test_report_and_cli(done, tmp_path, capsys):
    out, _ = done
    table = S.sweep_report(out, chart=str(tmp_path / "phase.png"))
    assert table.split("\n\n")[0].count("\n") == 7 and "branch found" in table  # header, rule, 6 points and (tmp_path / "phase.png").exists()
    assert sweep_cli.main([str(out), "--report"]) == 0
    assert "| prolate |" in capsys.readouterr().out
    assert sweep_cli.main([str(tmp_path / "x"), "--reduced-volume", "1.5"]) == 2


def test_bad_grids():
    with pytest.raises(ValueError, match=r"reduced volumes must be in \(0, 1\)"):
        S.sweep("unused", [1.2])
    with pytest.raises(ValueError, match="kappa_b must be > 0"):
        S.sweep("unused", [0.8], kappa_bs=[-1.0])
    with pytest.raises(ValueError, match="neither one of sphere, prolate, oblate, stomatocyte, pear nor a mesh file"):
        S.sweep("unused", [0.8], shapes=["cube"])
    assert not os.path.exists("unused")


@pytest.mark.parametrize("mesh, expected", [
    (helfrich.icosphere(3), "sphere"),
    (helfrich.ellipsoid(1, 1, 2.0, resolution=3), "prolate"),
    (helfrich.ellipsoid(1.3, 1.3, 0.6, resolution=3), "oblate"),
    (helfrich.ellipsoid(1, 1, 1.02, resolution=3), "sphere"),  # within 3 % of round
    # (1, 1.15, 1.3) was here: equally spaced axes, a tie decided by rounding (the moments of the
    # symmetric mesh are exactly proportional), so it flipped when the eigen-solve's inputs moved
    (helfrich.ellipsoid(1, 1.1, 1.3, resolution=3), "prolate"),  # two short axes closer than the long one
    (helfrich.ellipsoid(1, 1.2, 1.3, resolution=3), "oblate"),  # two long axes closer than the short one
])
def test_classify_shape_by_axes(mesh, expected):
    assert S.classify_shape(mesh, helfrich.mean_curvature(mesh)) == expected


def test_classify_shape_pear_is_a_prolate_asymmetric_along_its_long_axis():
    """A prolate spheroid whose upper half is stretched (z -> 1.6 z for z > 0) is a pear; the
    same stretch of both halves is an up-down symmetric prolate."""
    m = helfrich.ellipsoid(1, 1, 1.6, resolution=3)
    V = m.vertices.copy()
    V[V[:, 2] > 0, 2] *= 1.6
    pear = m.with_vertices(V)
    assert S.classify_shape(pear, helfrich.mean_curvature(pear)) == "pear"
    V = m.vertices.copy()
    V[:, 2] *= 1.6
    both = m.with_vertices(V)
    assert S.classify_shape(both, helfrich.mean_curvature(both)) == "prolate"


def test_classify_shape_stomatocyte_needs_negative_H_and_asymmetry():
    """tests/data/stomatocyte_v055_642.vtu: helfrich.relax(helfrich.stress.invaginated_start(3),
    reduced_volume=0.55, max_iter=1500), e = 1.9930 (Seifert's stomatocytes: ~1.98), with its
    lumped H; 23 % of its area has H < 0."""
    stoma = helfrich.read(Path(__file__).parent / "data" / "stomatocyte_v055_642.vtu")
    H = stoma.point_data["H"]
    np.testing.assert_allclose(H, helfrich.mean_curvature(stoma, "lumped"), rtol=1e-10, atol=1e-12)
    assert S.classify_shape(stoma, H) == "stomatocyte"
    # the same axes with H > 0 everywhere are not a stomatocyte ...
    assert S.classify_shape(stoma, np.abs(H)) != "stomatocyte"
    # ... and negative H on an up-down symmetric shape is not one either
    prolate = helfrich.ellipsoid(1, 1, 2.0, resolution=3)
    assert S.classify_shape(prolate, -helfrich.mean_curvature(prolate)) == "prolate"


def test_other_settings_never_reuse_old_points(done, tmp_path):
    """A rerun with another resolution (or any result-changing option) computes new points: the
    old ones reused them before, and the manifest claimed the new settings."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    old = {p.parent.name for p in out.glob("points/*/summary.json")}
    recs = S.sweep(out, [0.9], shapes=("prolate",), resolution=1, workers=1)
    (pid, r), = recs.items()
    assert pid not in old and r["n_vertices"] == 42  # level 1: a new, coarser point
    recs2 = S.sweep(out, [0.9], shapes=("prolate",), resolution=2, workers=1, gtol=1e-6)
    assert set(recs2).isdisjoint(old | {pid})
    m = json.loads((out / "manifest.json").read_text())
    assert m["parameters"]["resolution"] == 2 and m["parameters"]["relax"]["gtol"] == 1e-6


def test_damaged_summary_is_recomputed(done, tmp_path, caplog):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    bad = next(out.glob("points/prolate*v=0.8*/summary.json"))
    bad.write_text('{"status": "conv')  # truncated by a crash
    with caplog.at_level(logging.WARNING, logger="helfrich.sweep"):
        recs = S.sweep(out, V, shapes=("prolate", "oblate"), resolution=2, workers=1)
    assert any(str(bad) in r.getMessage() and "recomputing" in r.getMessage() for r in caplog.records)
    assert json.loads(bad.read_text())["status"] == "converged" and len(recs) == 6


def test_interrupted_points_rerun(done, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    f = next(out.glob("points/oblate*v=0.7*/summary.json"))
    s = json.loads(f.read_text())
    f.write_text(json.dumps({**s, "status": "interrupted"}))
    recs = S.sweep(out, V, shapes=("prolate", "oblate"), resolution=2, workers=1)
    assert recs[f.parent.name]["status"] == "converged"


def test_a_live_lock_refuses_a_second_sweep(tmp_path):
    import platform

    out = tmp_path / "locked"
    (out / "points").mkdir(parents=True)
    (out / ".lock").write_text(f"{platform.node()} {os.getpid()}")  # this test process: alive
    with pytest.raises(ValueError, match=r"another sweep \(pid \d+ on .*\) is writing"):
        S.sweep(out, [0.9], shapes=("prolate",), resolution=1, workers=1)
    dead = subprocess_pid_that_exited()
    (out / ".lock").write_text(f"{platform.node()} {dead}")  # stale: taken over
    recs = S.sweep(out, [0.9], shapes=("prolate",), resolution=1, workers=1)
    assert len(recs) == 1 and not (out / ".lock").exists()


def subprocess_pid_that_exited() -> int:
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_cli_exit_code_names_failed_points(tmp_path, capsys):
    import meshio

    ico = helfrich.icosphere(1)
    bad = tmp_path / "open.vtu"
    meshio.write(bad, meshio.Mesh(ico.vertices, [("triangle", ico.faces[1:])]))
    code = sweep_cli.main([str(tmp_path / "s"), "--reduced-volume", "0.9", "--shapes", f"prolate,{bad}",
                           "--resolution", "1", "--workers", "1", "-q"])
    err = capsys.readouterr().err
    assert code == 1 and "1 point(s) did not converge: open_" in err


def test_manifest_after_every_point_and_chains_in_parallel(tmp_path, monkeypatch):
    """One shape, two H0 chains of two points, two workers: the manifest is rewritten as each
    point finishes (not once per chain), each chain's second point starts from the first's mesh
    only after it finished, and the two chains overlap in time."""
    counts = []
    write_manifest = S._write_manifest

    def spy(out, meta, records):
        counts.append(len(records))
        write_manifest(out, meta, records)

    monkeypatch.setattr(S, "_write_manifest", spy)
    recs = S.sweep(tmp_path, [0.95, 0.9], H0s=(0.0, 0.5), shapes=("prolate",), resolution=1, workers=2)
    assert len(recs) == 4 and all(r["status"] == "converged" for r in recs.values())
    assert counts == [0, 1, 2, 3, 4]  # the initial manifest, then one rewrite per finished point
    chains = {}
    for r in recs.values():
        chains.setdefault(r["H0"], {})[r["v"]] = r
    for c in chains.values():
        assert c[0.9]["warm_start"] and not c[0.95]["warm_start"]
        assert c[0.9]["started"] >= c[0.95]["finished"]
    a, b = chains[0.0], chains[0.5]
    assert max(a[0.95]["started"], b[0.95]["started"]) < min(a[0.95]["finished"], b[0.95]["finished"])


def test_area_difference_axis_chains_along_v_and_reports(tmp_path):
    """A bilayer-coupling sweep: one chain per Delta a walking v down; every point ends at its
    Delta a and v; the report has the axis and the found Delta a, and the chart is the (v, Delta a)
    diagram. A Delta a0 axis without the ADE modulus is refused."""
    recs = S.sweep(tmp_path, [0.9, 0.88], area_differences=[1.04, 1.05], shapes=("prolate",), resolution=2,
                   workers=2)
    assert len(recs) == 4
    by = {(r["v"], r["da"]): r for r in recs.values()}
    # at v = 0.9, Delta a = 1.05 is on the SC prolate line (1.0504): a prolate, from which the chain
    # warm-starts; 1.04 lies between the SC lines, where the BC shape is triaxial (Heinrich,
    # Svetina and Žekš 1993), another branch, so that chain restarts from its own start at 0.88
    assert by[(0.9, 1.05)]["branch"] == "prolate" and by[(0.9, 1.04)]["branch"] == "triaxial"
    for r in recs.values():
        assert r["status"] == "converged", r["message"]
        assert r["reduced_area_difference"] == pytest.approx(r["da"], abs=1e-9)
        assert r["reduced_volume"] == pytest.approx(r["v"], abs=1e-9)
        assert r["warm_start"] is (r["v"] == 0.88 and r["da"] == 1.05) and len(r["multipliers"]) == 3
    table = S.sweep_report(tmp_path)
    assert "| Delta a |" in table and "Delta a found" in table and "| 1.05 |" in table
    assert "lowest-energy branch" in table and f"| 0.88 | 1.05 | {by[(0.88, 1.05)]['branch']} |" in table
    with pytest.raises(ValueError, match="needs the ADE term"):
        S.sweep(tmp_path / "ade", [0.9], area_differences0=[1.1], shapes=("prolate",))


def test_area_difference_given_as_an_option_is_part_of_the_point_identity():
    """Without a Delta a axis, an options-wide reduced_area_difference changes every result, so
    it must change the point ids (a rerun with another value must not reuse the old points); on
    a Delta a axis the point's own value is in its id and the options' value does not matter."""
    base = helfrich.RelaxOptions(reduced_area_difference=1.04)
    other = base.replace(reduced_area_difference=1.05)
    assert S.settings_digest(base, 2, True) != S.settings_digest(other, 2, True)
    assert S.settings_digest(base, 2, True, axes=["da"]) == S.settings_digest(other, 2, True, axes=["da"])
    a = S.sweep_points([0.9], settings=S.settings_digest(base, 2, True), area_differences=[1.04])
    b = S.sweep_points([0.9], settings=S.settings_digest(base, 2, True), area_differences=[1.05])
    assert a[0]["id"] != b[0]["id"]


def test_points_record_stability_and_saddles_are_kept_and_drawn_open(tmp_path, monkeypatch):
    """With escape_saddles=False the oblate branch at v = 0.8 (a saddle: two negative eigenvalues,
    -2.526 and -2.518 kappa_b/R0^4 at 642 vertices, the two members of a mode that is not
    axisymmetric, cos and sin of its angle) stays a point of the sweep with status 'saddle'; the
    table says unstable and the phase diagram draws it with an open marker. (One was counted
    until the rotation about the axis stopped being excluded from the spectrum: it had hidden
    the second member.)"""
    recs = S.sweep(tmp_path, [0.8], shapes=("prolate", "oblate"), resolution=3, workers=1, escape_saddles=False)
    by = {r["shape"]: r for r in recs.values()}
    assert by["prolate"]["status"] == "converged" and by["prolate"]["stability"]["n_negative"] == 0
    assert by["oblate"]["status"] == "saddle" and by["oblate"]["stability"]["n_negative"] == 2
    assert all(r["polished_from"] is None for r in recs.values())  # recorded; fixed meshes never polish
    assert all(r["drift_control_from"] is None for r in recs.values())  # recorded; fixed meshes have no drift control
    drawn = []
    monkeypatch.setattr(S, "phase_diagram_chart", lambda pts, path, title=None, notes=(): drawn.extend(pts))
    table = S.sweep_report(tmp_path, chart=str(tmp_path / "phase.png"))
    assert "unstable (2)" in table and "| stable |" in table
    assert {(p[2], p[3]) for p in drawn} == {("prolate", False), ("oblate", True)}
    assert sweep_cli.main([str(tmp_path), "--reduced-volume", "0.8", "--resolution", "3", "--workers", "1",
                           "--no-escape-saddles"]) == 0  # a saddle is a result, not a failure


def test_a_point_that_left_its_branch_is_not_carried_down_the_chain(done):
    """Continuation never carries another branch's mesh: after an oblate point that ended on
    another branch (the 162-vertex oblate at v = 0.8, a saddle, escapes to the prolate), the chain's next
    point starts from its own oblate start; after one that kept its branch, it warm-starts."""
    _, recs = done
    chain = sorted((r for r in recs.values() if r["shape"] == "oblate"), key=lambda r: r["v"])  # walked upwards
    assert any(r["branch"] != "oblate" for r in chain[:-1])  # the case this test is about occurs
    for prev, nxt in zip(chain, chain[1:]):
        assert nxt["warm_start"] == (prev["branch"] == "oblate"), (prev["id"], prev["branch"], nxt["warm_start"])


def test_report_names_the_ground_state_and_the_branches_not_reached(done, monkeypatch):
    """Per v, the report's second table gives the lowest-energy stable branch of all the starts
    (checked against the records), the next branch's gap, and a line for every requested branch a
    start did not reach; the chart gets the same lines."""
    out, recs = done
    drawn = []
    monkeypatch.setattr(S, "phase_diagram_chart", lambda pts, path, title=None, notes=(): drawn.extend(notes))
    table = S.sweep_report(out, chart=str(out / "unused.png"))
    stable = [r for r in recs.values() if r["status"] == "converged" and not r["stability"].get("n_negative")]
    for v in V:
        best = min((r for r in stable if r["v"] == v), key=lambda r: r["e"])
        assert f"| {v:g} | {best['branch']} | {best['e']:.4f} |" in table
    missed = sorted({r["v"] for r in recs.values() if r["shape"] == "oblate" and r["branch"] != "oblate"}, reverse=True)
    assert missed  # in this sweep the oblate start leaves its branch at v = 0.8 (a saddle) or above
    line = f"requested branch oblate not reached at v = {', '.join(f'{v:g}' for v in missed)} (found prolate)"
    assert line in table and drawn == [line]
    assert "requested branch prolate" not in table


def _readme_sweep_arguments() -> list:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    line = next(ln for ln in readme.splitlines() if ln.startswith("helfrich-sweep out/phase --reduced-volume"))
    return line.split()[1:]


@pytest.mark.slow
def test_the_readmes_sweep_finds_both_branches_and_the_oblate_ground_state(tmp_path, monkeypatch):
    """The README's sweep, as written (642-vertex starts, continuation on): prolate and oblate
    points both appear, each within 2.5 % of Seifert's energy for its branch, and at v = 0.6 the
    ground state named by the report is the oblate (Seifert: 1.956 against 2.06 for the prolate)."""
    args = _readme_sweep_arguments()
    args[0] = str(tmp_path / "phase")
    monkeypatch.chdir(tmp_path)
    sweep_cli.main(args)  # 1 if a point did not converge (the prolate at v = 0.6 may not): reported below
    rows = [json.loads(f.read_text()) for f in (tmp_path / "phase" / "points").glob("*/summary.json")]
    assert len(rows) == 16
    done_ = [r for r in rows if r["status"] == "converged"]
    assert {r["branch"] for r in done_} == {"prolate", "oblate"}
    for r in done_:
        ref = {"prolate": SEIFERT_PROLATE, "oblate": SEIFERT_OBLATE}[r["branch"]]
        assert abs(r["e"] / ref[r["v"]] - 1) < 0.025, (r["id"], r["branch"], r["e"])
    ground = S.ground_states(done_)
    assert ground[(0.6, 0.0, 1.0, None, None)]["branch"] == "oblate"
    assert "| 0.6 | oblate |" in S.sweep_report(tmp_path / "phase")


def test_faceted_points_are_no_ground_state():
    """A finished point whose mesh has an edge far sharper than the rest (a crease or cone it
    does not resolve) has a discrete energy that is too low: it must not be named the ground
    state, and the report says where such points are."""
    def rec(shape, e, faceted=False):
        return {"shape": shape, "v": 0.95, "H0": 0.0, "kappa_b": 1.0, "da": 1.03, "da0": None, "e": e,
                "status": "converged", "branch": shape, "stability": {}, "faceted": faceted}

    records = [rec("prolate", 1.064, faceted=True), rec("pear", 1.14), rec("oblate", 1.20)]
    ground = S.ground_states(records)
    assert [r["branch"] for r in ground.values()] == ["pear"]
    assert S._faceted_lines(records) == ["faceted (an unresolved crease or cone), not a ground state: prolate start at "
                                         "v = 0.95, da = 1.03"]
    assert S._faceted_lines(records[1:]) == []
    # nor is it the next branch: the gap is to the oblate
    table = S._ground_state_table(records, ["da"], {"da": "Delta a"})
    assert "| 0.95 | 1.03 | pear | 1.1400 | oblate, +0.0600 |" in table


def _sleep(seconds):
    import time

    time.sleep(seconds)
    return seconds


@pytest.mark.skipif(not hasattr(__import__("signal"), "pthread_kill"), reason="needs pthread_kill")
def test_a_signal_delivered_to_another_thread_still_stops_the_wait():
    """The kernel may hand a process's SIGINT or SIGTERM to any of its threads; Python then runs
    the handler only when the main thread next wakes. Here the signal goes to a helper thread
    while the main thread waits for a point that takes 30 s: the wait must give the handler its
    turn within about WAIT_POLL_S (before the poll it waited for the point, and a sweep ran on
    60 s after SIGINT in a loaded suite)."""
    import signal
    import threading
    import time

    class Woken(Exception):
        pass

    def handler(signum, frame):
        raise Woken

    previous = signal.signal(signal.SIGUSR1, handler)
    pool = S._LocalPool(1)
    try:
        fut = pool.submit(_sleep, 30.0)
        threading.Thread(target=lambda: (time.sleep(0.5), signal.pthread_kill(threading.get_ident(),
                                                                                signal.SIGUSR1))).start()
        t = time.perf_counter()
        with pytest.raises(Woken):
            pool.wait_any({fut})
        assert time.perf_counter() - t < 0.5 + 2 * S.WAIT_POLL_S + 1.0
    finally:
        signal.signal(signal.SIGUSR1, previous)
        pool.abort()
