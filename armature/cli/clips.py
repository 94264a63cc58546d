"""``armature clips [--json]``: the built-in motion clips (``clip:NAME`` for ``--motion``)."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "clips", help="list the built-in motion clips",
        description="List the motion clips of the library (the product's own and the folders "
                    "in $ARMATURE_CLIPS): use one as `--motion clip:NAME` with `armature "
                    "retarget` or `armature rig`.")
    p.add_argument("--json", action="store_true", help="print the list as JSON (every fact of "
                                                       "clips.json)")
    p.set_defaults(func=run)


def _kind(c: dict) -> str:
    if c["loop"]:
        return "loop, in place" if c["in_place"] else "loop"
    return "take"


def run(args: argparse.Namespace) -> int:
    from armature.clips import library

    clips = [c.info() for c in library().values()]
    if args.json:
        print(json.dumps(clips, indent=2))
        return 0
    if not clips:
        print("no clips installed (add a folder of BVH files with ARMATURE_CLIPS=DIR)")
        return 0
    print(f"{'clip':<36} {'seconds':>7} {'fps':>6} {'frames':>6}  {'kind':<14} {'CMU':<7} "
          "description [licence]")
    for c in clips:
        print(f"clip:{c['name']:<31} {c['duration_s'] or 0:7.2f} {c['fps'] or 0:6.1f} "
              f"{c['frames']:6d}  {_kind(c):<14} {c.get('cmu_trial') or '-':<7} "
              f"{c['description'] or c['title']} [{c['licence'] or 'no licence file'}]")
    return 0
