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
