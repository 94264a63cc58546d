"""``armature skeleton MESH -o OUT.bvh``: a 17-joint BVH skeleton that sits inside the mesh."""

from __future__ import annotations

import argparse
import json
import re
import sys

AXIS_CHOICES = ["auto", "+x", "-x", "+y", "-y", "+z", "-z"]


def register(sub) -> None:
    p = sub.add_parser(
        "skeleton",
        help="human mesh -> 17-joint BVH skeleton in the mesh's own coordinates",
        description="Recognize the body on the mesh's curve skeleton, place the 17 canonical "
                    "joints and write a one-frame rest-pose BVH whose joints sit inside the "
                    "mesh (same coordinates and units). A verdict other than good is "
                    "printed on stderr ('check': the BVH is written, look at what it names; "
                    "'unusable': exit status 2, no BVH, the markers that would settle it).",
    )
    # let "--up -z" work like "--up=-z": argparse takes "-z" for an option unless it looks
    # like a negative number, so axis names join the numbers (no option here is -x/-y/-z)
    p._negative_number_matcher = re.compile(r"^-(\d+$|\d*\.\d+$|[xyzXYZ]$)")
    p.add_argument("mesh", help="input mesh (OBJ, PLY, STL, OFF, glTF/GLB, FBX)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.bvh", help="BVH to write")
    p.add_argument("--report", metavar="R.json",
                   help="write joint positions, bone lengths, up/forward, curve-skeleton "
                        "statistics, timings and the verdict (quality); written also when the "
                        "skeleton is unusable")
    p.add_argument("--up", default="auto", choices=AXIS_CHOICES,
                   help="up axis (default: detected, feet to head)")
    p.add_argument("--forward", default="auto", choices=AXIS_CHOICES,
                   help="facing direction (default: detected from the feet)")
    p.add_argument("--markers", metavar="M.json",
                   help="optional hints: JSON {name: [x, y, z]} in mesh coordinates for chin, "
                        "groin, left/right wrist, elbow, knee or any joint name; the marked "
                        "joints snap to them (README: Markers)")
    p.add_argument("--part", metavar="NAME", help="use only this part (OBJ group, glTF mesh)")
    p.add_argument("--naming", default="biovision", choices=["biovision", "mixamo"],
                   help="joint names: biovision (LeftShoulder …) or mixamo (mixamorig:LeftArm …)")
    p.add_argument("--preview", metavar="OUT.png",
                   help="draw the mesh, curve skeleton and joints, front and side")
    p.add_argument("--target-vertices", type=int, default=5000, metavar="N",
                   help="vertices of the contraction proxy (default 5000)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from armature.bvh import write_bvh
    from armature.errors import ArmatureError
    from armature.fileio import atomic_output
    from armature.skeleton import build_skeleton, raise_if_unusable

    if args.target_vertices < 100:
        raise ArmatureError(f"--target-vertices must be at least 100, got {args.target_vertices}")
    markers = None
    if args.markers:
        from armature.skeleton.markers import load_markers

        markers = load_markers(args.markers)
    res = build_skeleton(args.mesh, up=args.up, forward=args.forward, part=args.part,
                         target_vertices=args.target_vertices, naming=args.naming,
                         markers=markers)
    if args.report and args.mesh.lower().endswith(".fbx"):
        from armature.mesh.fbx import source_frame_report

        res.report["source_frame"] = source_frame_report(args.mesh)
    if args.report:  # also for an unusable skeleton: the report says why
        with atomic_output(args.report) as f:
            json.dump(res.report, f, indent=1)
            f.write("\n")
    raise_if_unusable(res, args.mesh)  # exit 2, no BVH: the message names the markers
    write_bvh(res.motion, args.output)
    if res.quality is not None and res.quality.verdict != "good":
        print(f"armature skeleton: {res.quality.verdict}: {res.quality.reason}",
              file=sys.stderr)
    if args.preview:
        from armature.mesh import load_mesh
        from armature.skeleton.preview import draw_preview

        mesh = load_mesh(args.mesh, part=args.part)
        draw_preview(args.preview, mesh.vertices, res.curve, res.joints, res.end_sites,
                     res.report["up"]["vector"], res.report["forward"]["vector"],
                     title=f"{args.mesh}")
    return 0
