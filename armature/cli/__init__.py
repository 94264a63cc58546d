"""The ``armature`` command line: one module per subcommand, each with ``register(sub)``.

A subcommand module defines ``register(subparsers)`` which adds its parser and sets
``func`` (called with the parsed namespace, returns an exit status). Errors derived from
:class:`armature.errors.ArmatureError` (and OSError on the user's files) are printed as one
line on stderr with exit status 2; nothing else reaches the user as a traceback unless
``ARMATURE_DEBUG=1``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from armature.errors import ArmatureError

# Subcommand modules, in the order `armature --help` lists them.
COMMANDS = [
    "armature.cli.curve_skeleton",
    "armature.cli.skeleton",
    "armature.cli.motion",
    "armature.cli.retarget",
    "armature.cli.rig",
    "armature.cli.clips",
    "armature.cli.bvh",
    "armature.cli.serve",
]


def build_parser() -> argparse.ArgumentParser:
    from armature.cli.options import OneLineParser

    parser = OneLineParser(
        prog="armature",
        description="Mesh -> animation skeleton, Kinect -> BVH motion, and retargeting.",
    )
    from armature import __version__

    parser.add_argument("--version", action="version", version=f"armature {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser



def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # a usage error (one line already printed), --help, --version
        return e.code if isinstance(e.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except ArmatureError as e:
        if os.environ.get("ARMATURE_DEBUG"):
            raise
        print(f"armature {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        if os.environ.get("ARMATURE_DEBUG"):
            raise
        where = f"{e.filename}: " if e.filename else ""
        print(f"armature {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
