"""``armature bvh info FILE`` and ``armature bvh convert IN -o OUT [--order ZXY] [--fps N]``."""

from __future__ import annotations

import argparse
import json
import warnings


def register(sub: argparse._SubParsersAction) -> None:
    from armature.cli import options

    p = sub.add_parser("bvh", help="inspect or convert BVH motion files",
                       description="Inspect a BVH file, or rewrite it with another rotation "
                                   "order or frame rate.")
    cmds = p.add_subparsers(dest="bvh_command", metavar="ACTION", required=True)

    info = cmds.add_parser("info", help="print joints, frames, frame rate and rotation orders")
    info.add_argument("file", help="a .bvh file")
    info.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    info.add_argument("--joints", action="store_true", help="also list every joint")
    info.set_defaults(func=run_info)

    conv = cmds.add_parser("convert", help="rewrite a BVH (rotation order, frame rate)")
    conv.add_argument("input", help="the .bvh to read")
    conv.add_argument("-o", "--output", required=True, help="the .bvh to write (atomically)")
    conv.add_argument("--order", default=None, metavar="ORDER",
                      help="rotation order of every joint, e.g. ZXY (default: keep each joint's)")
    conv.add_argument("--fps", type=options.fps, default=None,
                      help="resample to this frame rate (slerp; default: keep)")
    conv.add_argument("--decimals", type=int, default=6,
                      help="digits after the decimal point (default 6)")
    conv.set_defaults(func=run_convert)


def _read(path: str):
    from armature.bvh import BVHWarning, read_bvh

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BVHWarning)
        motion = read_bvh(path)
    notes = [str(w.message) for w in caught if issubclass(w.category, BVHWarning)]
    return motion, notes


def summary(motion) -> dict:
    """Plain-data description of a motion (what ``armature bvh info`` prints)."""
    from collections import Counter

    import numpy as np

    from armature.bvh import rest_positions

    skel = motion.skeleton
    J = skel.num_joints
    orders = Counter(skel.rotation_order(j) or "none" for j in range(J))
    rest = rest_positions(skel)
    extent = np.ptp(rest, axis=0) if J else np.zeros(3)
    return {
        "joints": J,
        "roots": [skel.names[r] for r in skel.roots],
        "end_sites": len(skel.end_sites),
        "channels": skel.num_channels,
        "frames": motion.num_frames,
        "frame_time": motion.frame_time,
        "fps": round(motion.fps, 6),
        "duration_s": round(motion.duration, 6),
        "rotation_orders": dict(sorted(orders.items())),
        "joints_with_position_channels": sum(skel.has_position(j) for j in range(J)),
        "rest_extent_xyz": [round(float(x), 6) for x in extent],
    }


def run_info(args: argparse.Namespace) -> int:
    motion, notes = _read(args.file)
    info = summary(motion)
    if args.joints:
        skel = motion.skeleton
        info["joint_list"] = [
            {"name": n, "parent": skel.names[p] if p >= 0 else None,
             "channels": list(skel.channels[j])}
            for j, (n, p) in enumerate(zip(skel.names, skel.parents.tolist(), strict=True))
        ]
    info["warnings"] = notes
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"file:      {args.file}")
    print(f"joints:    {info['joints']} ({info['end_sites']} end sites, roots: {', '.join(info['roots'])})")
    print(f"channels:  {info['channels']} per frame")
    print(f"frames:    {info['frames']} at {info['fps']:g} fps ({info['duration_s']:g} s)")
    orders = ", ".join(f"{o} x{n}" for o, n in info["rotation_orders"].items())
    print(f"orders:    {orders}")
    ext = info["rest_extent_xyz"]
    print(f"rest size: {ext[0]:g} x {ext[1]:g} x {ext[2]:g} (file units)")
    for n in notes:
        print(f"warning:   {n}")
    for j in info.get("joint_list", []):
        print(f"  {j['name']} <- {j['parent'] or '-'}  [{' '.join(j['channels'])}]")
    return 0


def run_convert(args: argparse.Namespace) -> int:
    from armature.bvh import resample, write_bvh
    from armature.errors import ArmatureError

    motion, notes = _read(args.input)
    for n in notes:
        print(f"warning: {n}")
    if args.fps is not None:
        try:
            motion = resample(motion, args.fps)
        except ArmatureError as e:
            raise type(e)(f"{args.input}: {e}") from None
    if not 0 <= args.decimals <= 12:
        raise ArmatureError(f"--decimals must be between 0 and 12, got {args.decimals}")
    try:
        write_bvh(motion, args.output, order=args.order, decimals=args.decimals)
    except ValueError as e:  # e.g. a bad --order
        raise ArmatureError(f"{args.input}: {e}") from None
    print(f"wrote {args.output}: {motion.num_frames} frames at {motion.fps:g} fps")
    return 0
