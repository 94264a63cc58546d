"""``armature curve-skeleton MESH -o OUT.json``: the 1D curve skeleton of a mesh.

Writes the CONVENTIONS.md JSON (nodes, edges, radius, vertex_node for every input
vertex, stats) in the mesh's own coordinates and units; optionally OBJ polylines and
the contracted proxy as PLY. Shows stage / iteration progress on a terminal (stderr),
nothing when stderr is not a TTY. Every output is written atomically after the whole
computation succeeded.
"""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "curve-skeleton",
        help="extract the 1D curve skeleton of a mesh (Laplacian contraction)",
        description="Extract the 1D curve skeleton of a mesh (OBJ, PLY, STL, OFF, GLB, glTF "
        "with embedded buffers) by Laplacian contraction and edge collapse.",
    )
    p.add_argument("mesh", help="input mesh file")
    p.add_argument("-o", "--output", required=True, help="output JSON (nodes, edges, radius, vertex_node, stats)")
    p.add_argument("--obj", default=None, help="also write the skeleton as OBJ polylines")
    p.add_argument("--contracted", default=None, help="also write the contracted proxy mesh as PLY")
    p.add_argument(
        "--target-vertices", type=int, default=5000,
        help="working resolution of the contraction proxy (default 5000)",
    )  # fmt: skip
    p.add_argument("--part", default=None, help="use only this part (OBJ group, glTF mesh), e.g. body")
    p.set_defaults(func=run)


class _Progress:
    """One self-overwriting status line on a TTY."""

    def __init__(self, stream):
        self.stream = stream
        self.last = None

    def __call__(self, stage: str, fraction: float) -> None:
        text = f"\rcurve-skeleton: {stage:<12} {100 * fraction:5.1f}%"
        if text != self.last:
            self.stream.write(text)
            self.stream.flush()
            self.last = text

    def done(self) -> None:
        if self.last is not None:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from armature.curve_skeleton import (
        compute_curve_skeleton,
        write_contracted_ply,
        write_json,
        write_obj,
    )
    from armature.errors import ArmatureError
    from armature.mesh import load_mesh

    if args.target_vertices < 100:
        raise ArmatureError(f"--target-vertices must be at least 100, not {args.target_vertices}")
    progress = _Progress(sys.stderr) if sys.stderr.isatty() else None
    try:
        if progress:
            progress("loading", 0.0)
        mesh = load_mesh(args.mesh, part=args.part)
        skel = compute_curve_skeleton(mesh, target_vertices=args.target_vertices, progress=progress)
    finally:
        if progress:
            progress.done()
    skel.stats["input"] = str(args.mesh)
    if args.part:
        skel.stats["part"] = args.part
    write_json(skel, args.output)
    if args.obj:
        write_obj(skel, args.obj)
    if args.contracted:
        write_contracted_ply(skel, args.contracted)
    return 0
