"""``armature rig MESH [--motion MOTION] -o OUT.glb``: the mesh bound to its skeleton with
skin weights (geodesic voxel binding), as a glTF 2.0 binary; with a motion, animated."""

from __future__ import annotations

import argparse
import json
import math


def register(sub: argparse._SubParsersAction) -> None:
    from armature.cli import options

    p = sub.add_parser(
        "rig", help="rig and skin a mesh (optionally animated) as a .glb",
        description="Build the 17-joint skeleton of a human mesh (or take --skeleton), compute "
                    "skin weights (geodesic voxel binding, at most 4 joints per vertex; the "
                    "report's \"weights\" entry says how they were made) and write the skinned "
                    "mesh as glTF 2.0 binary. With --motion (a BVH, an FBX take, or a Kinect recording that "
                    "`armature motion` reads) the motion is retargeted onto the skeleton and "
                    "stored as an animation. The GLB follows glTF: Y-up, metres (--height, or the unit "
                    "inferred from the character's size), feet on the ground, hips above the "
                    "origin, facing +Z; the report's \"gltf\" entry says what was applied.")
    p.add_argument("mesh", help="input mesh (.obj, .ply, .off, .stl, .glb, .gltf, .fbx)")
    p.add_argument("-o", "--output", required=True, help="output .glb")
    p.add_argument("--motion", default=None,
                   help="motion to attach (.bvh, an .fbx take, a recording, or clip:NAME from `armature clips`)")
    p.add_argument("--skeleton", default=None, metavar="SKEL.bvh",
                   help="use this skeleton (its rest pose in the mesh's space) instead of building one")
    p.add_argument("--part", default=None, help="rig only this named part of the file")
    p.add_argument("--up", default="auto", help="up axis for skeleton building (auto, +y, -z, …)")
    p.add_argument("--forward", default="auto", help="facing axis for skeleton building")
    p.add_argument("--height", type=options.number(0, math.inf, "metres", low_open=True), default=None, metavar="METRES",
                   help="scale the character to this height in the GLB (default: infer the "
                        "file's unit — m, dm, cm, mm or inch — from its size; reported)")
    p.add_argument("--map", default=None, metavar="MAP.json",
                   help='joint pairs overriding the automatic mapping when retargeting: '
                        '{"target": "source" | null} (as `armature retarget --map`)')
    p.add_argument("--fps", type=options.fps, default=None,
                   help="frame rate of the animation (default: the motion's own)")
    p.add_argument("--in-place", action="store_true", help="retarget with no horizontal root travel")
    p.add_argument("--feet", default="none", choices=("lock", "none"),
                   help="lock: pin the heel, ball or toe that is down during foot contacts when "
                        "retargeting (two-bone leg IK, feet kept on the floor; default none)")
    p.add_argument("--report", default=None, metavar="R.json", help="write a JSON report here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from armature.fileio import atomic_output
    from armature.rig.pipeline import rig_file

    mapping = None
    if args.map:
        from armature.retarget import load_map

        mapping = load_map(args.map)
    rig = rig_file(args.mesh, skeleton=args.skeleton, motion=args.motion, part=args.part,
                   up=args.up, forward=args.forward, in_place=args.in_place, feet=args.feet,
                   height=args.height, mapping=mapping, fps=args.fps)
    rig.write_glb(args.output)
    if args.report:
        rig.report["output"] = str(args.output)
        with atomic_output(args.report, "w", encoding="utf-8") as f:
            json.dump(rig.report, f, indent=2, default=str)
            f.write("\n")
    return 0
