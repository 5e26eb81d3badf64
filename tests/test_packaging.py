"""One version, the files a citable, typed package ships."""

import re
from pathlib import Path

import helfrich

ROOT = Path(__file__).resolve().parent.parent


def test_version_in_one_place():
    from helfrich._version import __version__

    assert helfrich.__version__ == __version__
    assert 'dynamic = ["version"]' in (ROOT / "pyproject.toml").read_text()
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(r'^version: "(.+)"$', cff, re.M).group(1) == __version__
    assert "Neunteufel" in cff and "Numerical shape optimization of the Canham-Helfrich-Evans bending energy" in cff


def test_shipped_files():
    assert (Path(helfrich.__file__).parent / "py.typed").exists()
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    assert (ROOT / "CHANGELOG.md").read_text().startswith("# Changelog")
