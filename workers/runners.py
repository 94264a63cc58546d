"""What each job kind does: call the core on a local input file and write artifacts.

Pure shell code: parse options, call ``armature.*``, serialize the results. Each runner
takes the input path, the job parameters, a scratch directory and a ``progress(stage,
fraction)`` callback, and returns ``(result_summary, {artifact_name: path})``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from api_schemas.jobs import SkeletonQuality
from app.jsonutil import json_default, to_plain

Progress = Callable[[str, float], None]


def _write_json(path: Path, data) -> Path:
    from armature.fileio import atomic_output

    with atomic_output(path) as f:
        if isinstance(data, str):
            f.write(data)
        else:
            json.dump(data, f, default=json_default, indent=1)
    return path


def run_skeleton(path: Path, params: dict, workdir: Path, progress: Progress):
    from armature.bvh import write_bvh
    from armature.skeleton import build_skeleton, raise_if_unusable
    from armature.skeleton.markers import parse_markers

    t0 = time.perf_counter()
    markers = params.get("markers")
    res = build_skeleton(path, up=params.get("up", "auto"), forward=params.get("forward", "auto"),
                         part=params.get("part"),
                         target_vertices=int(params.get("target_vertices", 5000)),
                         naming=params.get("naming", "biovision"), progress=progress,
                         markers=parse_markers(markers, "markers") if markers else None,
                         **params.get("_limits", {}))
    t_build = time.perf_counter() - t0
    # unusable: the job fails; its problem names the markers that would settle it
    raise_if_unusable(res, str(path))
    progress("writing", 0.97)
    arts: dict[str, Path] = {}
    arts["skeleton.bvh"] = workdir / "skeleton.bvh"
    write_bvh(res.motion, arts["skeleton.bvh"])
    curve = getattr(res, "curve", None)
    if curve is not None:
        arts["curve_skeleton.json"] = _write_json(workdir / "curve_skeleton.json", curve.to_json())
        contracted = getattr(curve, "contracted_vertices", None)
        faces = getattr(curve, "proxy_faces", None)
        if contracted is not None and faces is not None:
            import trimesh

            arts["contracted.ply"] = workdir / "contracted.ply"
            trimesh.Trimesh(vertices=contracted, faces=faces, process=False).export(
                arts["contracted.ply"], file_type="ply")
    report = to_plain(res.report)
    if path.suffix.lower() == ".fbx":
        from armature.mesh.fbx import source_frame_report

        report["source_frame"] = source_frame_report(path)
    report.setdefault("timings", {})
    if isinstance(report["timings"], dict):
        report["timings"].setdefault("total_s", round(t_build, 3))
    arts["report.json"] = _write_json(workdir / "report.json", report)
    summary = {
        "up": report.get("up"), "forward": report.get("forward"),
        "warnings": report.get("warnings", []), "markers": report.get("markers", []),
        "method": report.get("method"),
        "quality": SkeletonQuality.model_validate(report["quality"]).model_dump(mode="json"),
        "joint_pieces": [p["joint"] for p in report.get("joint_pieces", [])],
        "joints": len(res.skeleton.names), "joint_names": list(res.skeleton.names),
        "timings": report.get("timings"), "seconds": round(t_build, 3),
    }
    return summary, arts


def run_motion(path: Path, params: dict, workdir: Path, progress: Progress):
    from armature.bvh import read_bvh, write_bvh

    t0 = time.perf_counter()
    arts: dict[str, Path] = {}
    if path.suffix.lower() == ".bvh":
        # a finished BVH (e.g. CMU mocap): validated by parsing, stored byte for byte
        progress("validating", 0.1)
        motion = read_bvh(path, max_frames=params.get("_limits", {}).get("max_frames"))
        arts["motion.bvh"] = path
        report = {"format": "bvh", "stored_as_is": True}
    elif path.suffix.lower() == ".fbx":
        from armature.fbx import read_fbx_motion

        progress("converting", 0.1)
        lim = params.get("_limits", {})
        motion, report = read_fbx_motion(path, fps=params.get("fps"),
                                         max_frames=lim.get("max_frames"),
                                         max_bytes=lim.get("max_bytes"))
        progress("writing", 0.9)
        arts["motion.bvh"] = workdir / "motion.bvh"
        write_bvh(motion, arts["motion.bvh"])
    else:
        from armature.motion import convert_file

        progress("converting", 0.1)
        motion, report = convert_file(path, format=params.get("format", "auto"),
                                      body=params.get("body"),
                                      filter=params.get("filter", "one-euro"),
                                      fps=params.get("fps"),
                                      units=params.get("units", "cm"),
                                      origin=params.get("origin", "floor"),
                                      **params.get("_limits", {}))
        progress("writing", 0.9)
        arts["motion.bvh"] = workdir / "motion.bvh"
        write_bvh(motion, arts["motion.bvh"])
        report = to_plain(report)
    arts["report.json"] = _write_json(workdir / "report.json", report)
    frames = int(getattr(motion, "num_frames", len(getattr(motion, "frames", []) or [])))
    frame_time = float(getattr(motion, "frame_time", 0.0) or 0.0)
    summary = {
        "format": report.get("format"), "frames": frames,
        "fps": round(1.0 / frame_time, 3) if frame_time else None,
        "duration_s": round(frames * frame_time, 3) if frame_time else None,
        "joints": len(motion.skeleton.names), "seconds": round(time.perf_counter() - t0, 3),
    }
    if "bodies" in report:  # the performer and every body seen (id, tracked frames)
        summary["body"] = report.get("body")
        summary["bodies"] = report["bodies"]
    return summary, arts


RUNNERS = {"skeleton": run_skeleton, "motion": run_motion}
