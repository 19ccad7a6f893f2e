"""The ``mpcvs`` command line, installed with the Python package."""

from __future__ import annotations

import signal
import sys

from . import _core


def main(argv=None) -> int:
    """Run ``mpcvs`` with ``argv`` (default: the process's arguments)."""
    args = list(sys.argv if argv is None else ["mpcvs", *argv])
    # The Rust command handles Ctrl-C like the native binary: it stops.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    return int(_core.cli(args))


if __name__ == "__main__":
    sys.exit(main())
