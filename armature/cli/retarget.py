"""``armature retarget --skeleton SKEL.bvh --motion MOTION.bvh -o OUT.bvh``: play a motion on
another skeleton (other names, proportions, rest pose or up axis)."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    from armature.cli import options

    p = sub.add_parser(
        "retarget", help="play a BVH motion on another skeleton",
        description="Retarget a BVH motion onto a target skeleton: joints are matched by name "
                    "(canonical, CMU, 3ds Max, Mixamo, Kinect, Blender, Unity/VRM families) "
                    "and hierarchy, every target bone follows its source bone frame by frame, "
                    "the root path is scaled by the ratio of leg lengths. The output keeps "
                    "the target's hierarchy, names, offsets and axes.")
    p.add_argument("--skeleton", required=True, help="target skeleton (.bvh; its rest pose is used)")
    p.add_argument("--motion", required=True,
                   help="source motion (.bvh, an .fbx take, or clip:NAME of the built-in library: `armature clips`)")
    p.add_argument("-o", "--output", required=True, help="output .bvh")
    p.add_argument("--map", default=None, metavar="MAP.json",
                   help='joint pairs overriding the automatic mapping: {"target": "source" | null}')
    p.add_argument("--in-place", action="store_true", help="no horizontal root travel")
    p.add_argument("--feet", default="none", choices=("lock", "none"),
                   help="lock: pin the heel, ball or toe that is down during foot contacts "
                        "(two-bone leg IK, feet kept on the floor; default none)")
    p.add_argument("--fps", type=options.fps, default=None,
                   help="output frame rate (default: the motion's own)")
    p.add_argument("--report", default=None, metavar="R.json",
                   help="write the mapping used and per-bone direction errors here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from armature.bvh import read_bvh, write_bvh
    from armature.clips import read_motion_source
    from armature.errors import ArmatureError
    from armature.fileio import atomic_output
    from armature.retarget import load_map, retarget

    target = read_bvh(args.skeleton).skeleton
    source = read_motion_source(args.motion)
    overrides = load_map(args.map) if args.map else None
    try:
        motion, report = retarget(target, source, mapping=overrides, in_place=args.in_place,
                                  feet=args.feet, fps=args.fps)
    except ArmatureError as e:
        raise type(e)(f"{args.motion} onto {args.skeleton}: {e}") from None
    write_bvh(motion, args.output)
    if args.report:
        report.update(skeleton=str(args.skeleton), motion=str(args.motion),
                      output=str(args.output))
        with atomic_output(args.report, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
            f.write("\n")
    return 0
