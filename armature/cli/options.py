"""Option types shared by the subcommands, and a parser whose errors are one line.

Numbers given on the command line are checked where argparse reads them: ``float()``
accepts ``inf``, ``nan`` and ``1e400`` (infinity), which no option of ours means, so
every numeric option goes through one of these types instead of plain ``float``.
"""

from __future__ import annotations

import argparse
import math
import sys

from armature.errors import ArmatureError


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser, but a usage error is one line on stderr (the usage text is one
    ``--help`` away), as every other error of the command line (exit status 2)."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def fps(text: str) -> float:
    """``--fps``: a finite frame rate within :data:`armature.limits.MIN_FPS` –
    :data:`~armature.limits.MAX_FPS`."""
    from armature.limits import check_fps

    try:
        return check_fps(text, "the frame rate")
    except ArmatureError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def number(low: float, high: float, unit: str, *, low_open: bool = False):
    """A type for a finite number in [low, high] (``(low, high]`` with ``low_open``)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of {unit}, got {text!r}") from None
        ok = math.isfinite(v) and (v > low if low_open else v >= low) and v <= high
        if not ok:
            lo = f"above {low:g}" if low_open else f"at least {low:g}"
            hi = f" and at most {high:g}" if math.isfinite(high) else ", finite"
            raise argparse.ArgumentTypeError(f"must be a number of {unit} {lo}{hi}, got {text}")
        return v

    parse.__name__ = unit.replace(" ", "_")  # argparse names the type in some messages
    return parse


def integer(low: int, high: int = sys.maxsize):
    """A type for an integer in [low, high]."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"must be between {low:,} and {high:,}, got {text}")
        return v

    parse.__name__ = "integer"
    return parse
