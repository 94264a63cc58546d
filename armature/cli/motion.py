"""``armature motion RECORDING -o OUT.bvh``: a Kinect-family recording -> BVH motion."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    from armature.cli import options
    from armature.kinect import FORMATS

    p = sub.add_parser(
        "motion", help="convert a skeleton recording (Kinect v1/v2, Azure, MSR, NTU, generic) "
                       "or an FBX animation to BVH",
        description="Convert a skeleton recording to a BVH motion with fixed bone lengths "
                    "(Y up, right-handed, T-pose rest facing +Z, canonical joint names).")
    p.add_argument("recording", help="the recording file")
    p.add_argument("-o", "--output", required=True, help="output .bvh")
    p.add_argument("--format", default="auto", choices=("auto",) + FORMATS,
                   help="input format (default: detected from the content)")
    p.add_argument("--body", type=int, default=None,
                   help="body id to convert (default: the body tracked in most frames)")
    p.add_argument("--filter", default="one-euro", choices=("one-euro", "none"),
                   help="jitter filter on joint positions (default one-euro)")
    p.add_argument("--smoothing", type=float, default=None, metavar="SECONDS",
                   help="One Euro smoothing time of a still joint, seconds (default 0.25)")
    p.add_argument("--speed", type=float, default=None, metavar="M_PER_S",
                   help="One Euro speed at which the smoothing time halves, m/s (default 0.07)")
    p.add_argument("--fps", type=options.fps, default=None,
                   help="output frame rate (default: the recording's nominal rate)")
    p.add_argument("--units", default="cm", choices=("cm", "m", "mm"),
                   help="output length unit (default cm)")
    p.add_argument("--max-gap", type=options.number(0, 3600, "seconds"), default=None,
                   help="longest gap in seconds that is interpolated; longer ones hold (default 0.5)")
    p.add_argument("--origin", default="floor", choices=("floor", "keep"),
                   help="floor (default): at frame 0 the root stands above the origin on the "
                        "floor (y = 0), facing +Z; keep: the sensor's own placement")
    p.add_argument("--symmetric", action="store_true",
                   help="make left and right bone lengths equal")
    p.add_argument("--take", default=None,
                   help="FBX input: the take (animation stack) to convert (default: the first)")
    p.add_argument("--report", default=None, help="write a JSON report here")
    p.set_defaults(func=run)


def _keep_freed_memory() -> None:
    """Let glibc's malloc reuse freed blocks instead of handing them back to the kernel.

    The conversion makes many short-lived (frames × joints) temporaries of 1-30 MB. By
    default glibc maps each one with ``mmap`` (or trims the heap after it) and the next
    one is faulted in page by page again: for an 18,000-frame take that was ~1 s of
    system time out of ~2.7 s. Keeping arrays up to 32 MB in the heap and trimming it
    only above 512 MB of free space takes it to ~0.2 s; the peak resident size does not
    grow (freed blocks are reused, not added). Process-wide, so done here in the command
    (a short-lived process) and not in the library. No-op where mallopt does not exist.
    """
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    mallopt(m_mmap_threshold, 32 << 20)  # glibc's largest allowed value
    mallopt(m_trim_threshold, 512 << 20)


def run(args: argparse.Namespace) -> int:
    _keep_freed_memory()
    from armature.bvh import write_bvh
    from armature.fileio import atomic_output

    if args.recording.lower().endswith(".fbx"):  # an animation clip: its take, as keyed
        from armature.fbx import read_fbx_motion

        motion, report = read_fbx_motion(args.recording, take=args.take, fps=args.fps,
                                         units=args.units)
        return _write(motion, report, args, write_bvh, atomic_output)
    from armature.motion import OneEuroParams, convert_file_to_bvh

    kw = {}
    if args.max_gap is not None:
        kw["max_gap"] = args.max_gap
    if args.smoothing is not None or args.speed is not None:
        d = OneEuroParams()
        kw["one_euro_params"] = OneEuroParams(
            time_constant=d.time_constant if args.smoothing is None else args.smoothing,
            speed=d.speed if args.speed is None else args.speed)
    # a long Azure JSON take is converted and written a block of frames at a time
    report = convert_file_to_bvh(args.recording, args.output, format=args.format,
                                 body=args.body, filter=args.filter, fps=args.fps,
                                 units=args.units, origin=args.origin,
                                 symmetric=args.symmetric, **kw)
    return _finish(report, args, atomic_output)


def _write(motion, report, args, write_bvh, atomic_output) -> int:
    write_bvh(motion, args.output)
    return _finish(report, args, atomic_output)


def _finish(report, args, atomic_output) -> int:
    bodies = report.get("bodies") or []
    if len(bodies) > 1:  # the performer choice, where a user sees it
        import sys

        listed = ", ".join(f"{b['id']} ({b['tracked_frames']} frames)" for b in bodies[:5])
        more = f" and {len(bodies) - 5} more" if len(bodies) > 5 else ""
        how = "chosen with --body" if args.body is not None else \
            "most tracked frames, then nearest the sensor's centre line; --body ID picks another"
        print(f"armature motion: {len(bodies)} bodies: {listed}{more}; converted body "
              f"{report['body']} ({how})", file=sys.stderr)
    if args.report:
        report["output"] = str(args.output)
        with atomic_output(args.report, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
            f.write("\n")
    return 0
