"""Blender's automatic weights (bone heat, "With Automatic Weights") beside ours and the rigid
baseline, scored as ``../shared/tools/score_skin.py`` scores: the surface under the same 16
random poses of the artist's skeleton against the artist's own weights, % of height.

Blender (the ``bpy`` wheel, GPL) runs in a child process (``--blender-child``) and is never
imported by the product: each case's mesh is made a Blender mesh, the skeleton an armature
whose bones are the skeleton's segments (a joint with several children gets one bone per
child, named after it, all feeding the joint's vertex group), the mesh parented with
``ARMATURE_AUTO``; the vertex groups are read back, cut to 4 influences and normalized as
any glTF exporter would. Vertices Blender leaves without any weight ("Bone Heat Weighting:
failed to find solution for one or more bones") are counted and, for the score, bound
rigidly to their nearest bone, which favours Blender.

usage: python bench/skin_blender.py [CASE_DIR ...]   (default: every case with skin.npz)
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _blender_child(jobs_path: str, out_path: str) -> None:
    import bpy
    import numpy as np

    jobs = json.loads(Path(jobs_path).read_text())
    results = {}
    for job in jobs:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        d = np.load(job["npz"])
        V, F = d["V"], d["F"]
        mesh = bpy.data.meshes.new("m")
        mesh.from_pydata(V.tolist(), [], F.tolist())
        mesh.update()
        obj = bpy.data.objects.new("m", mesh)
        bpy.context.scene.collection.objects.link(obj)
        arm_data = bpy.data.armatures.new("a")
        arm = bpy.data.objects.new("a", arm_data)
        bpy.context.scene.collection.objects.link(arm)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.mode_set(mode="EDIT")
        groups = []
        for i, (a, b, j) in enumerate(zip(d["a"], d["b"], d["owner"], strict=True)):
            if np.linalg.norm(b - a) < 1e-9:
                b = a + [0, 1e-3, 0]
            bone = arm_data.edit_bones.new(f"s{i}")
            bone.head, bone.tail = a.tolist(), b.tolist()
            groups.append((bone.name, int(j)))
        bpy.ops.object.mode_set(mode="OBJECT")
        bpy.ops.object.select_all(action="DESELECT")
        obj.select_set(True)
        arm.select_set(True)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.parent_set(type="ARMATURE_AUTO")
        J = int(d["J"])
        W = np.zeros((len(V), J))
        index = {g.index: g.name for g in obj.vertex_groups}
        joint_of = dict(groups)
        for v in obj.data.vertices:
            for g in v.groups:
                name = index[g.group]
                if name in joint_of:
                    W[v.index, joint_of[name]] += g.weight
        out = Path(job["npz"]).with_suffix(".w.npy")
        np.save(out, W)
        results[job["case"]] = str(out)
    Path(out_path).write_text(json.dumps(results))


def main(argv=None):
    import numpy as np

    from armature.rig.weights import bone_segments, limit_influences, skin_weights

    data = Path(os.environ.get("ARMATURE_SHARED_DATA", ROOT.parent / "shared" / "data"))
    spec = importlib.util.spec_from_file_location("score_skin", data.parent / "tools" / "score_skin.py")
    score = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(score)
    names = score.armature_names()
    cases = [Path(c).resolve() for c in (argv or [])] or score.default_cases()
    poses = score.make_poses(16, 0, 50.0)
    tmp = Path(tempfile.mkdtemp(prefix="skin-blender-"))
    loaded, jobs = {}, []
    for case in cases:
        gt, V, F, Wa, has, present, ends = score.load_case(case)
        if gt.get("negative"):
            continue
        par, rest, skel = score.case_skeleton(gt, present, ends, names)
        a, b, owner = bone_segments(skel)
        npz = tmp / f"{case.name}.npz"
        np.savez(npz, V=V, F=F, a=a, b=b, owner=owner, J=skel.num_joints)
        jobs.append({"case": case.name, "npz": str(npz)})
        loaded[case.name] = (gt, V, F, Wa, has, present, par, rest, skel)
    (tmp / "jobs.json").write_text(json.dumps(jobs))
    subprocess.run([sys.executable, __file__, "--blender-child", str(tmp / "jobs.json"),
                    str(tmp / "out.json")], check=True, capture_output=True)
    blender = json.loads((tmp / "out.json").read_text())
    print(f"{'case':28s} {'verts':>6s} | {'ours':>11s} | {'Blender':>11s} {'unweighted':>10s} | "
          f"{'rigid':>11s}   (mean / p95 % of height)")
    rows = []
    for name, (gt, V, F, Wa, has, present, par, rest, skel) in loaded.items():
        cols = [score.CANON.index(k) for k in present]
        Wb = np.load(blender[name])
        none = Wb.sum(axis=1) <= 0
        idx, w = limit_influences(Wb, 4, fallback=score.rigid_weights(V, skel, list(range(
            skel.num_joints))).argmax(axis=1))
        sets = {"ours": score.dense(*skin_weights(V, F, skel), cols),
                "blender": score.dense(idx, w, cols), "rigid": score.rigid_weights(V, skel, cols)}
        h = float(gt["height"])
        err = {k: [] for k in sets}
        for pose in poses:
            A = score.joint_affines(present, par, rest, pose)
            pa = score.lbs(V[has], Wa[has], A)
            for k, Ws in sets.items():
                err[k].append(np.linalg.norm(score.lbs(V[has], Ws[has], A) - pa, axis=1))
        r = {k: score.stats(e, h) for k, e in err.items()}
        rows.append((r, int(none.sum())))
        print(f"{name:28s} {len(V):6d} | {r['ours'][0]:5.2f} {r['ours'][1]:5.2f} | "
              f"{r['blender'][0]:5.2f} {r['blender'][1]:5.2f} {int(none.sum()):10d} | "
              f"{r['rigid'][0]:5.2f} {r['rigid'][1]:5.2f}", flush=True)
    mean = {k: np.mean([r[k] for r, _ in rows], axis=0) for k in ("ours", "blender", "rigid")}
    print(f"{'MEAN':28s} {'':6s} | {mean['ours'][0]:5.2f} {mean['ours'][1]:5.2f} | "
          f"{mean['blender'][0]:5.2f} {mean['blender'][1]:5.2f} "
          f"{sum(n for _, n in rows):10d} | {mean['rigid'][0]:5.2f} {mean['rigid'][1]:5.2f}")
    print(f"characters Blender leaves partly unweighted: {sum(n > 0 for _, n in rows)} of {len(rows)}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--blender-child":
        _blender_child(sys.argv[2], sys.argv[3])
    else:
        main(sys.argv[1:])
