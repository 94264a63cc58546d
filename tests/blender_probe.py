"""Run by tests/test_blender.py in a subprocess with Blender as a Python module (``bpy``,
GPL: a test dependency only, never imported by the product): imports Armature's outputs
with Blender's own importers and writes what Blender sees as JSON.

    python tests/blender_probe.py JOBS.json RESULT.json

JOBS.json: a list of jobs, each ``{"kind": "bvh" | "glb" | "obj" | "ply", "path": ...}``
plus, for "bvh", ``frames`` (0-based motion frames) and for "glb", ``times`` (seconds).
The result lists, per job: what was created, the warnings Blender's importers logged, and
- bvh: every bone's head in world space at each frame (imported with Blender's axis
  conversion turned off, scale 1, so the numbers are the file's own);
- glb: the mesh object's evaluated (skinned) world vertices at each time, in Blender's
  Z-up world, the scene/object/mesh/armature/action names and the scene fps;
- obj / ply: vertex and face counts.
"""

from __future__ import annotations

import json
import logging
import sys

import bpy


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record):
        self.records.append(f"{record.levelname}: {record.getMessage()}")


def _reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _bvh(job):
    res = bpy.ops.import_anim.bvh(filepath=job["path"], global_scale=1.0, axis_forward="Y",
                                  axis_up="Z", rotate_mode="NATIVE", use_fps_scale=False,
                                  update_scene_fps=True, update_scene_duration=True,
                                  frame_start=1)
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    frames = {}
    for f in job["frames"]:
        scene.frame_set(1 + int(f))
        frames[str(f)] = {b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones}
    return {"result": sorted(res), "bones": [b.name for b in arm.data.bones], "frames": frames,
            "fps": scene.render.fps / scene.render.fps_base}


def _glb(job):
    res = bpy.ops.import_scene.gltf(filepath=job["path"])
    scene = bpy.context.scene
    meshes = [o for o in scene.objects if o.type == "MESH"]
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    fps = scene.render.fps / scene.render.fps_base
    out = {"result": sorted(res), "scene": scene.name, "fps": fps,
           "objects": sorted(o.name for o in scene.objects),
           "meshes": [o.data.name for o in meshes], "armatures": [o.name for o in arms],
           "actions": sorted(a.name for a in bpy.data.actions),
           "materials": sorted(m.name for m in bpy.data.materials),
           "images": sorted(i.name for i in bpy.data.images)}
    skinned = [o for o in meshes if any(m.type == "ARMATURE" for m in o.modifiers)]
    mesh = (skinned or meshes)[0]
    out["mesh_object"], out["mesh"] = mesh.name, mesh.data.name
    if arms:
        out["bones_rest"] = {b.name: list(arms[0].matrix_world @ b.head_local)
                             for b in arms[0].data.bones}
    start = end = None
    for a in bpy.data.actions:
        rng = a.frame_range
        start = rng[0] if start is None else min(start, rng[0])
        end = rng[1] if end is None else max(end, rng[1])
    out["frame_start"], out["frame_end"] = start, end
    # the rest (bind) pose: no animation evaluated
    if arms and arms[0].animation_data:
        arms[0].animation_data.action = None
        for b in arms[0].pose.bones:
            b.matrix_basis.identity()
    deps = bpy.context.evaluated_depsgraph_get()
    deps.update()
    ev = mesh.evaluated_get(deps)
    out["rest"] = [list(mesh.matrix_world @ v.co) for v in ev.data.vertices]
    _reset_actions(arms)
    poses = {}
    for t in job.get("times", []):
        frame = (start or 0.0) + t * fps
        scene.frame_set(int(frame), subframe=frame - int(frame))
        deps = bpy.context.evaluated_depsgraph_get()
        ev = mesh.evaluated_get(deps)
        poses[str(t)] = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
    out["poses"] = poses
    return out


def _reset_actions(arms):
    """Give the armature its imported action back after the rest-pose read."""
    if not arms:
        return
    actions = list(bpy.data.actions)
    if actions:
        if arms[0].animation_data is None:
            arms[0].animation_data_create()
        arms[0].animation_data.action = actions[0]
        slots = getattr(actions[0], "slots", None)
        if slots:
            arms[0].animation_data.action_slot = slots[0]


def _mesh_file(job, op):
    res = op(filepath=job["path"])
    objs = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    return {"result": sorted(res), "vertices": sum(len(o.data.vertices) for o in objs),
            "faces": sum(len(o.data.polygons) for o in objs),
            "edges": sum(len(o.data.edges) for o in objs)}


def main(jobs_path: str, out_path: str) -> None:
    jobs = json.load(open(jobs_path))
    results = []
    for job in jobs:
        _reset()
        collect = _Collect()
        loggers = [logging.getLogger(n) for n in ("glTFImporter", "glTFImporter_errors")]
        for lg in loggers:
            lg.addHandler(collect)
        try:
            kind = job["kind"]
            if kind == "bvh":
                r = _bvh(job)
            elif kind == "glb":
                r = _glb(job)
            elif kind == "obj":
                r = _mesh_file(job, bpy.ops.wm.obj_import)
            elif kind == "ply":
                r = _mesh_file(job, bpy.ops.wm.ply_import)
            else:
                raise ValueError(kind)
        finally:
            for lg in loggers:
                lg.removeHandler(collect)
        r["warnings"] = collect.records
        results.append(r)
    with open(out_path, "w") as f:
        json.dump(results, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
