"""Faults a user hits, replayed for real: the command runs in a subprocess, files are corrupted
on disk, signals are sent. Each test names the failure it guards against (issue: "nothing lost,
nothing mixed up"); the list is kept in docs/relax.md."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import helfrich

ENV = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(helfrich.__file__)))


def run(*argv, timeout=180):
    return subprocess.run([sys.executable, "-m", "helfrich", "relax", *map(str, argv)], capture_output=True,
                          text=True, env=ENV, timeout=timeout)


@pytest.fixture
def start(tmp_path):
    path = helfrich.write(tmp_path / "start.vtu", helfrich.ellipsoid(1, 1, 1.6, resolution=1))
    return path, path.read_bytes()


@pytest.mark.slow  # one subprocess per case
@pytest.mark.parametrize("flag", ["--summary", "--history", "--checkpoint", "-o"])
def test_no_output_may_overwrite_the_input(flag, start, tmp_path):
    """Each of these, pointed at the input mesh, overwrote it before (exit 0)."""
    src, before = start
    argv = [src, "--reduced-volume", "0.9", "--max-iter", "3", "-o", tmp_path / "out.vtu"]
    argv += [flag, src] if flag != "-o" else ["-o", src]
    proc = run(*argv)
    assert proc.returncode == 2, proc.stderr
    assert "never overwrites its input" in proc.stderr and proc.stderr.count("\n") == 1
    assert src.read_bytes() == before


def test_outputs_of_one_run_must_differ(start, tmp_path):
    src, _ = start
    out = tmp_path / "out.vtu"
    proc = run(src, "--max-iter", "3", "-o", out, "--summary", out)
    assert proc.returncode == 2 and "are the same file" in proc.stderr
    assert not out.exists()  # refused before any work


@pytest.mark.slow  # one subprocess per case
@pytest.mark.parametrize("argv, message", [
    (["-o", "x.docx"], "cannot write '.docx' meshes"),
    (["--views", "front"], "--views: unknown view(s) front"),
    (["--snapshot", "p.jpg"], "--snapshot writes a PNG picture"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be an integer >= 1"),
    (["--gtol", "-1"], "--gtol must be >= 0"),
    (["--smoothing", "0"], "--smoothing must be > 0"),
    (["--summary", "afile/x.json"], "cannot write in"),  # a folder that is a file
    (["--summary", "a" * 300 + ".json"], "file name too long"),
])
def test_bad_options_and_paths_fail_before_any_work(argv, message, tmp_path):
    (tmp_path / "afile").write_text("not a folder")
    proc = subprocess.run([sys.executable, "-m", "helfrich", "relax", "--generate", "ellipsoid", "--resolution", "1",
                           "--reduced-volume", "0.9", *argv], capture_output=True, text=True, env=ENV, timeout=120,
                          cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert not list(tmp_path.glob("*.vtu")) and not list(tmp_path.glob("*.npz"))


@pytest.mark.slow  # one subprocess per case
@pytest.mark.parametrize("argv, message", [
    (["--generate", "icosphere", "--radius", "-1"], "--radius must be > 0"),
    (["--generate", "irregular-icosphere", "--jitter", "0.7"], "--jitter must be below 0.5"),
    (["--generate", "icosphere", "--resolution", "12"], "at most 9"),
])
def test_generator_options_checked_up_front(argv, message, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "helfrich", "relax", *argv], capture_output=True, text=True, env=ENV,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr


def test_resume_refuses_another_mesh_with_the_same_counts(tmp_path):
    """Same vertex and face counts, other coordinates: accepted before (wrong e, "converged")."""
    a = helfrich.write(tmp_path / "a.vtu", helfrich.ellipsoid(1, 1, 1.6, resolution=1))
    b = helfrich.write(tmp_path / "b.vtu", helfrich.ellipsoid(1, 1.2, 1.4, resolution=1))
    ck = tmp_path / "a.ck.npz"
    assert run(a, "--reduced-volume", "0.9", "--max-iter", "3", "-o", tmp_path / "ra.vtu", "--checkpoint", ck,
               "-q").returncode == 1
    proc = run(b, "--reduced-volume", "0.9", "--resume", ck, "-o", tmp_path / "rb.vtu", "--checkpoint",
               tmp_path / "b.ck.npz")
    assert proc.returncode == 2 and "written for another input mesh" in proc.stderr, proc.stderr


def test_resume_refuses_other_physics_unless_allowed(tmp_path):
    a = helfrich.write(tmp_path / "a.vtu", helfrich.ellipsoid(1, 1, 1.6, resolution=1))
    ck = tmp_path / "a.ck.npz"
    base = [a, "--reduced-volume", "0.9", "-o", tmp_path / "r.vtu", "--checkpoint", ck, "-q"]
    assert run(*base, "--max-iter", "3").returncode == 1
    proc = run(*base, "--H0", "0.5", "--resume", ck)
    assert proc.returncode == 2 and "written with other options (H0 0.0 -> 0.5)" in proc.stderr, proc.stderr
    proc = run(*base, "--H0", "0.5", "--resume", ck, "--resume-with-new-options")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "r.json").read_text())
    assert any("changed options: H0 0.0 -> 0.5" in w for w in summary["warnings"])
    assert run(*base, "--max-iter", "0", "--resume", ck).returncode == 2  # resume with nothing to do


@pytest.mark.slow  # six subprocess pairs
@pytest.mark.parametrize("damage", ["truncated", "empty", "not_npz", "missing_key", "pickled", "bit_flip"])
def test_damaged_checkpoint_is_one_line(damage, tmp_path):
    a = helfrich.write(tmp_path / "a.vtu", helfrich.ellipsoid(1, 1, 1.6, resolution=1))
    ck = tmp_path / "a.ck.npz"
    assert run(a, "--reduced-volume", "0.9", "--max-iter", "3", "-o", tmp_path / "r.vtu", "--checkpoint", ck,
               "-q").returncode == 1
    data = ck.read_bytes()
    if damage == "truncated":
        ck.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        ck.write_bytes(b"")
    elif damage == "not_npz":
        ck.write_text("hello")
    elif damage == "missing_key":
        with np.load(ck) as z:
            arrays = {k: z[k] for k in z.files if k != "input_sha256"}
        np.savez(ck, **arrays)
    elif damage == "pickled":
        with np.load(ck) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["history"] = np.array([{"a": 1}], dtype=object)
        np.savez(ck, **arrays)
    else:  # one flipped byte inside the compressed payload: the zip CRC must catch it
        i = len(data) // 2
        ck.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
    proc = run(a, "--reduced-volume", "0.9", "--resume", ck, "-o", tmp_path / "r2.vtu", "--checkpoint",
               tmp_path / "new.npz")
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr
    assert err.startswith("helfrich-relax: error: ") and err.count("\n") == 1, err
    assert "checkpoint" in err and "allow_pickle" not in err


def long_run(out):
    """A relaxation that never converges (gtol = ftol = 0), returned once it iterates."""
    proc = subprocess.Popen([sys.executable, "-m", "helfrich", "relax", "--generate", "ellipsoid", "--axes", "1,1,0.35",
                             "--resolution", "4", "--reduced-volume", "0.6", "--gtol", "0", "--ftol", "0",
                             "--max-iter", "100000", "--checkpoint-every", "5", "-o", str(out), "--progress", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    line = proc.stdout.readline()
    while line and not line.startswith("it"):
        line = proc.stdout.readline()
    return proc


def test_sigterm_saves_state_and_is_reported_as_sigterm(tmp_path):
    out = tmp_path / "k.vtu"
    proc = long_run(out)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["status"] == "interrupted" and "SIGTERM" in summary["message"] and "Ctrl-C" not in summary["message"]
    assert summary["iterations"] > 0 and out.with_suffix(".checkpoint.npz").exists()
    assert helfrich.read(out).n_vertices == 2562  # the last good mesh, written in full
    assert not any("estimators disagree" in w for w in summary["warnings"])  # not at an equilibrium: no verdict


def test_json_outputs_are_strict(tmp_path):
    """No bare NaN: the first history record has no gradient-norm change yet, and evaluation-only
    summaries have no multipliers; both must be null, which every JSON parser accepts."""
    out = tmp_path / "p.vtu"
    assert run("--generate", "ellipsoid", "--resolution", "1", "--reduced-volume", "0.9", "--max-iter", "5",
               "-o", out, "-q").returncode == 1
    for path in (out.with_suffix(".json"), out.with_suffix(".history.jsonl")):
        text = path.read_text()
        assert "NaN" not in text and "Infinity" not in text
        for chunk in ([text] if path.suffix == ".json" else text.splitlines()):
            json.loads(chunk, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c} in {path.name}"))


def test_mesh_owns_its_arrays():
    """Editing the caller's arrays after construction must not change a validated mesh."""
    ico = helfrich.icosphere(1)
    V, F = ico.vertices.copy(), ico.faces.copy()
    m = helfrich.Mesh(V, F)
    F[0] = F[0, ::-1]  # would break the orientation
    V[0] += 10.0
    assert np.array_equal(m.faces, ico.faces) and np.array_equal(m.vertices, ico.vertices)
    assert V.flags.writeable and F.flags.writeable  # the caller's arrays stay theirs
    with pytest.raises(ValueError):
        m.faces[0, 0] = 1
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0


def test_evaluation_reports_self_intersections(tmp_path):
    """--max-iter 0 runs the crossing test too: two overlapping spheres are flagged, not just scored."""
    a = helfrich.icosphere(2)
    two = helfrich.Mesh(np.vstack([a.vertices, a.vertices + [1.0, 0, 0]]), np.vstack([a.faces, a.faces + a.n_vertices]))
    src = helfrich.write(tmp_path / "two.vtu", two)
    proc = run(src, "--max-iter", "0", "-o", tmp_path / "e.vtu", "-q")
    assert proc.returncode == 0 and "intersects itself (34 pairs" in proc.stderr, proc.stderr
    assert json.loads((tmp_path / "e.json").read_text())["self_intersections"] == 34


@pytest.mark.slow  # a 144-iteration relaxation in a subprocess (about 4 s)
def test_oblate_start_at_v_03_is_self_intersecting_not_converged(tmp_path):
    """The case users hit: v = 0.3 from the (1, 1, 0.35) oblate ellipsoid at 642 vertices reaches
    a small gradient with the two dimples passing through each other (measured: 38 crossing
    pairs, e 2.7552). It must end ``self_intersecting`` with exit 1, and the pairs it reports
    must be those an independent brute-force test finds on the written mesh."""
    from test_intersections import brute_force

    out = tmp_path / "ob.vtu"
    proc = run("--generate", "ellipsoid", "--axes", "1,1,0.35", "--resolution", "3", "--reduced-volume", "0.3",
               "-o", out, "-q")
    summary = json.loads(out.with_suffix(".json").read_text())
    assert proc.returncode == 1 and summary["status"] == "self_intersecting", proc.stderr
    pairs = brute_force(helfrich.read(out))
    assert len(pairs) > 0 and f"intersects itself ({len(pairs)} pairs" in summary["message"]


def test_rewriting_an_output_keeps_its_permissions(tmp_path):
    out = tmp_path / "e.vtu"
    base = ["--generate", "icosphere", "--resolution", "1", "--max-iter", "0", "-o", out, "-q"]
    assert run(*base).returncode == 0
    os.chmod(out, 0o640)
    os.chmod(out.with_suffix(".json"), 0o600)
    assert run(*base).returncode == 0
    assert (out.stat().st_mode & 0o777, out.with_suffix(".json").stat().st_mode & 0o777) == (0o640, 0o600)


def test_a_second_signal_does_not_lose_the_outputs(tmp_path):
    """SIGTERM stops the run; a SIGINT right after lands while it finishes (report, checkpoint,
    mesh, summary, history). Before, only the checkpoint survived that."""
    out = tmp_path / "k.vtu"
    proc = long_run(out)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    for path in (out, out.with_suffix(".json"), out.with_suffix(".history.jsonl"), out.with_suffix(".checkpoint.npz")):
        assert path.exists(), (path.name, err)
    assert json.loads(out.with_suffix(".json").read_text())["status"] == "interrupted"


def test_after_the_first_signal_the_next_ones_are_recorded_not_raised():
    """The first SIGTERM stops the work (Terminated); a SIGINT and a SIGTERM while its exception
    unwinds, before any critical section is entered, are recorded instead of raised. This is the
    window in which the test above lost the output mesh under load (Python's own SIGINT handler
    was still in place). Signals are delivered synchronously here, so no timing is involved."""
    from helfrich.interrupts import Terminated, first_signal_stops

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    unwound = False
    with first_signal_stops() as again:
        try:
            signal.raise_signal(signal.SIGTERM)
            raise AssertionError("the first signal was not raised")
        except Terminated:
            signal.raise_signal(signal.SIGINT)  # would raise KeyboardInterrupt with Python's handler
            signal.raise_signal(signal.SIGTERM)
            unwound = True
    assert unwound and again.signals == [signal.SIGINT, signal.SIGTERM] and again.name == "SIGTERM"
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    with pytest.raises(KeyboardInterrupt), first_signal_stops() as again:  # Ctrl-C first
        signal.raise_signal(signal.SIGINT)
    assert not again


def test_temporary_files_of_a_killed_run_are_removed(tmp_path):
    """SIGKILL runs no cleanup: the next write of the same output removes what it left."""
    out = tmp_path / "e.vtu"
    stale = [tmp_path / ".e.vtu.k1l2m3.vtu", tmp_path / ".e.json.x9y8z7.json"]
    for f in stale:
        f.write_text("half-written")
    assert run("--generate", "icosphere", "--resolution", "1", "--max-iter", "0", "-o", out, "-q").returncode == 0
    assert not any(f.exists() for f in stale) and out.exists()
    assert not list(tmp_path.glob(".*"))  # and leaves none of its own


@pytest.mark.parametrize("scale", [1e150, 1e40, 1e-40, 1e-160])
def test_huge_and_tiny_meshes_relax_like_ordinary_ones(scale):
    """Coordinates of 1e150 overflowed ("Factor is exactly singular"), of 1e-160 were "zero area".
    W is scale invariant (H0 scaled like 1/length), so the run must match the unit one: same e to
    1e-12, same iterations, multipliers scaled by 1/L^2, areas by L^2 where float64 holds them."""
    base = helfrich.ellipsoid(1, 1, 1.4, resolution=2)
    ref = helfrich.relax(base, reduced_volume=0.9, H0=0.3, max_iter=300)
    r = helfrich.relax(helfrich.Mesh(base.vertices * scale, base.faces), reduced_volume=0.9, H0=0.3 / scale,
                       max_iter=300)
    assert r.status == "converged" and r.iterations == ref.iterations
    assert r.e == pytest.approx(ref.e, rel=1e-12) and r.terms.H0 == 0.3 / scale
    if scale > 1e-100:  # at 1e-160 the area (1e-320) is a denormal float: only a few digits left
        assert r.terms.area == pytest.approx(ref.terms.area * scale**2, rel=1e-12)
        assert r.multipliers[0] == pytest.approx(ref.multipliers[0] / scale**2, rel=1e-10)
    assert any("scaled to radius 1" in w for w in r.warnings)
    # the stability check too: the same spectrum in units of kappa_b / R0^4, eigenvalues scaled by
    # 1/L^4 where float64 holds them
    assert r.stability.checked and r.stability.n_negative == ref.stability.n_negative == 0
    np.testing.assert_allclose(r.stability.to_dict()["lowest_reduced"], ref.stability.to_dict()["lowest_reduced"],
                               rtol=1e-6)
    if 1e-60 < scale < 1e60:
        np.testing.assert_allclose(r.stability.eigenvalues, ref.stability.eigenvalues / scale**4, rtol=1e-6)


def _children(pid):
    """Live (not zombie) processes whose parent is ``pid``, from /proc."""
    out = []
    for stat in os.listdir("/proc"):
        if stat.isdigit():
            try:
                with open(f"/proc/{stat}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(stat))
    return out


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            state = fh.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow  # three real sweeps
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_killed_sweep_leaves_no_workers(sig, tmp_path):
    """A sweep stopped by SIGTERM or Ctrl-C stops its workers and says so in one line; killed by
    SIGKILL (no cleanup possible in the parent), its workers die with it. Before, they computed
    on for minutes."""
    # PYTHONFAULTHANDLER: a sweep that hangs is sent SIGABRT below and prints where its threads are
    # preexec_fn: the sweep starts with Ctrl-C at its default, as from a terminal. An ignored signal
    # is inherited through exec, and Python keeps it ignored; in a full xdist suite the pytest
    # worker had SIGINT ignored by then (/proc status SigIgn 0x1001006: SIGINT and SIGQUIT), so
    # the sweep ignored the SIGINT below and ran on past the 60 s
    proc = subprocess.Popen([sys.executable, "-m", "helfrich", "sweep", str(tmp_path / "s"), "--reduced-volume",
                             "0.9,0.8,0.7,0.6", "--shapes", "prolate,oblate", "--resolution", "4", "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(ENV, PYTHONFAULTHANDLER="1"),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 60
    workers = []
    while time.time() < deadline and len(workers) < 2:
        time.sleep(0.2)
        workers = _children(proc.pid)
    assert len(workers) >= 2, "the sweep did not start its workers"
    time.sleep(1.0)  # the workers are relaxing now
    proc.send_signal(sig)
    try:
        proc.wait(timeout=60)  # not communicate(): orphaned workers would hold the pipes open
    except subprocess.TimeoutExpired:  # seen once, in a full suite on a loaded machine: say where it hangs
        alive = [w for w in workers if _alive(w)]
        proc.send_signal(signal.SIGABRT)
        time.sleep(5.0)
        for pid in [proc.pid, *alive]:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        err = proc.stderr.read()
        pytest.fail(f"the sweep did not exit within 60 s of {sig.name} (workers still alive: {alive}); "
                    f"its stderr, with the threads' stacks at SIGABRT:\n{err[-12000:]}")
    err = proc.stderr.read() if sig != signal.SIGKILL else ""
    proc.stdout.close(), proc.stderr.close()
    if sig != signal.SIGKILL:
        assert proc.returncode == 130 and err.strip().endswith("helfrich-sweep: interrupted"), err
        assert "Traceback" not in err
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), [w for w in workers if _alive(w)]


@pytest.mark.slow  # a real sweep
def test_sweep_reports_each_point_as_it_finishes(tmp_path):
    """One chain of three points: each point's line must appear as that point finishes (they all
    came together when the whole chain ended), once."""
    proc = subprocess.Popen([sys.executable, "-m", "helfrich", "sweep", str(tmp_path / "s"), "--reduced-volume",
                             "0.95,0.9,0.85", "--shapes", "prolate", "--resolution", "3", "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    seen = []
    for line in proc.stdout:
        if line.startswith("  prolate_"):
            seen.append((line.split(":")[0].strip(), time.monotonic()))
        if len(seen) == 3:
            break
    rest, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0
    assert [s[0].split("_v=")[1].split("_")[0] for s in seen] == ["0.95", "0.9", "0.85"]
    # relaxing a 642-vertex point takes a good fraction of a second: lines printed together at
    # the end of the chain would arrive within milliseconds
    assert seen[2][1] - seen[0][1] > 0.2, "the points were reported together, not as they finished"
    assert not any(line.startswith("  prolate_") for line in rest.splitlines())  # each once
