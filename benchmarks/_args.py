"""Argument types and the entry point shared by the benchmark scripts (run as
``python benchmarks/X.py``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from vlink.errors import VlinkError


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1, else argparse's one-line usage error."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def run(main: Callable[[], int | None]) -> NoReturn:
    """Run a benchmark's ``main`` and exit with its status. A :class:`VlinkError` (a user's
    mistake: a --data folder that is not a dataset, a missing or corrupt model, a bad
    config) ends the script with one line naming it and status 2, as ``vlink`` does."""
    try:
        code = main()
    except VlinkError as e:
        print(f"{Path(sys.argv[0]).stem}: error: {e}", file=sys.stderr)
        sys.exit(2)
    sys.exit(int(code or 0))
