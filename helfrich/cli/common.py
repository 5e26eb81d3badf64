"""What every command shares: ``--version``, ``-v``/``-q`` logging levels and one error
policy (library errors and bad input are one line on stderr and exit code 2; Ctrl-C is 130).

The commands parse, call the library, report and return an exit code; the library never exits.
They also let glibc keep freed memory for reuse (:mod:`helfrich.allocator`; off with
``HELFRICH_KEEP_FREED_MEMORY=0``).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys

from .._version import __version__
from ..allocator import keep_freed_memory_unless_disabled
from ..errors import HelfrichError

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED", "add_common_arguments", "finite",
           "configure_logging", "run_command"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

_HANDLER_NAME = "helfrich-cli"


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """``--version``, ``-v`` and ``-q`` on ``parser``."""
    parser.add_argument("--version", action="version", version=f"helfrich {__version__}")
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument("-v", "--verbose", action="store_true", help="also print debugging detail")
    loud.add_argument("-q", "--quiet", action="store_true", help="print nothing but warnings and errors")


def finite(text: str) -> float:
    """argparse type: a finite float."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def configure_logging(verbose: bool = False, quiet: bool = False) -> None:
    """Send the ``helfrich`` loggers to stdout as bare lines: INFO by default, DEBUG with
    ``-v``, WARNING with ``-q``. Replaces the handler of an earlier call (tests call many
    commands in one process)."""
    root = logging.getLogger("helfrich")
    for h in list(root.handlers):
        if h.get_name() == _HANDLER_NAME:
            root.removeHandler(h)
    handler = logging.StreamHandler(sys.stdout)
    handler.set_name(_HANDLER_NAME)
    handler.setFormatter(logging.Formatter("%(message)s"))
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)


def run_command(prog: str, parser: argparse.ArgumentParser, run, argv=None) -> int:
    """Parse ``argv``, set up logging and call ``run(args) -> exit code`` under the error policy."""
    args = parser.parse_args(argv)
    configure_logging(getattr(args, "verbose", False), getattr(args, "quiet", False))
    # a batch run reuses freed memory instead of page-faulting every temporary anew (about 1.2-2x
    # faster energy + gradient on large meshes; helfrich.allocator)
    keep_freed_memory_unless_disabled()
    try:
        return run(args)
    except (HelfrichError, ValueError, OSError, ImportError) as exc:  # ImportError: a missing extra
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.strerror}: {exc.filename!r}"
    return " ".join(text.split())
