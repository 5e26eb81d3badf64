"""The command-line tools: ``helfrich-relax`` (:mod:`helfrich.cli.relax`), ``helfrich-sweep``
(:mod:`helfrich.cli.sweep`) and ``helfrich-chart`` (:mod:`helfrich.cli.chart`), also reachable
as ``python -m helfrich relax|sweep|chart``. They share one error policy and the logging
flags (:mod:`helfrich.cli.common`).
"""

from .relax import build_parser, main

__all__ = ["main", "build_parser"]
