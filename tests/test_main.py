"""The three commands share --version, -q/-v and one error policy; python -m helfrich reaches them."""

import os
import subprocess
import sys

import pytest

import helfrich
from helfrich.__main__ import main as module_main
from helfrich.cli import chart, relax, sweep

COMMANDS = {"relax": relax.main, "sweep": sweep.main, "chart": chart.main}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_version_on_every_command(name, capsys):
    with pytest.raises(SystemExit) as exc:
        COMMANDS[name](["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"helfrich {helfrich.__version__}"


@pytest.mark.parametrize("name, argv", [
    ("relax", ["--generate", "icosphere", "--gtol", "-1"]),
    ("sweep", ["out-unused", "--reduced-volume", "1.5"]),
    ("chart", ["history", "missing.jsonl"]),
])
def test_one_error_policy(name, argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert COMMANDS[name](argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"helfrich-{name}: error: ") and err.count("\n") == 1


def test_quiet_and_verbose(tmp_path, capsys):
    base = ["--generate", "icosphere", "--resolution", "1", "--max-iter", "0", "-o", str(tmp_path / "x.vtu")]
    assert relax.main(base + ["-q"]) == 0
    assert capsys.readouterr().out == ""
    assert relax.main(base) == 0
    assert "W = " in capsys.readouterr().out
    with pytest.raises(SystemExit):
        relax.main(base + ["-q", "-v"])  # mutually exclusive


def test_python_dash_m(tmp_path, capsys):
    assert module_main(["--version"]) == 0 and helfrich.__version__ in capsys.readouterr().out
    assert module_main(["frobnicate"]) == 2 and "unknown command 'frobnicate'" in capsys.readouterr().err
    out = tmp_path / "s.vtu"
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(helfrich.__file__)))
    proc = subprocess.run([sys.executable, "-m", "helfrich", "relax", "--generate", "icosphere", "--resolution", "1",
                           "--max-iter", "0", "-o", str(out), "-q"], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.exists()


def test_keep_freed_memory_applies_on_linux_glibc_and_changes_no_result():
    # a fresh interpreter: the settings are process-wide. They must be in effect where they apply
    # (this suite runs on Linux with glibc) and must not change a single digit of a result.
    import subprocess
    import sys

    code = ("import helfrich, numpy as np\n"
            "m = helfrich.irregular_icosphere(3, seed=1)\n"
            "a = helfrich.energy_and_gradient(m, H0=0.3).gradient\n"
            "ok = helfrich.keep_freed_memory()\n"
            "b = helfrich.energy_and_gradient(m.with_vertices(m.vertices), H0=0.3).gradient\n"
            "print(ok, helfrich.keep_freed_memory(), bool(np.array_equal(a, b)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    glibc = sys.platform.startswith("linux") and __import__("platform").libc_ver()[0] == "glibc"
    assert out == ([str(glibc)] * 2 + ["True"])


def test_import_adapts_glibc_thresholds_so_freed_temporaries_are_reused():
    # A fresh interpreter per case: the thresholds are process-wide. A call that makes and frees
    # twelve 1 MiB temporaries, twice. glibc alone trims its heap above twice the largest block it
    # has freed from a mapping (here 1 MiB), so the second call faults the pages again (3072 of
    # 4 KiB); after ``import helfrich`` (trim threshold 60 MiB) it reuses them.
    import platform
    import subprocess
    import sys

    if not (sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"):
        pytest.skip("glibc's malloc only")
    code = ("import resource, helfrich, numpy as np\n"
            "def faults(): return resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
            "def call(): a = [np.ones(2**17) for _ in range(12)]; del a\n"
            "call(); f = faults(); call(); print(faults() - f)\n")
    pages = {}
    for setting in ("1", "0"):
        env = dict(os.environ, HELFRICH_KEEP_FREED_MEMORY=setting)
        pages[setting] = int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                            env=env).stdout)
    assert pages["1"] < 300, pages  # reused heap: no fresh pages
    assert pages["0"] > 2000, pages  # the premise: without it the heap is trimmed and faulted anew


def test_the_commands_keep_freed_memory_unless_disabled(monkeypatch):
    import helfrich.allocator as alloc

    calls = []
    monkeypatch.setattr(alloc, "keep_freed_memory", lambda: calls.append(1) or True)
    monkeypatch.setenv(alloc.ENV_VARIABLE, "0")
    assert alloc.keep_freed_memory_unless_disabled() is False and calls == []
    monkeypatch.setenv(alloc.ENV_VARIABLE, "1")
    assert alloc.keep_freed_memory_unless_disabled() is True and calls == [1]


def test_a_command_run_keeps_freed_memory(monkeypatch, tmp_path):
    import helfrich.cli.common as common

    calls = []
    monkeypatch.setattr(common, "keep_freed_memory_unless_disabled", lambda: calls.append(1))
    assert relax.main(["--generate", "icosphere", "--resolution", "1", "--max-iter", "0", "-o", str(tmp_path / "s.vtu"),
                       "-q"]) == 0
    assert calls == [1]
