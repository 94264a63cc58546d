"""Runs in a child process: read an FBX file with ufbx and copy what we use into plain arrays.

Why a child process: the ``ufbx`` 0.0.5 binding (the only Python binding that exposes the
skin clusters' bind matrices and evaluates animation) crashed the interpreter here — a
segfault when a list property (``scene.meshes``) is iterated a second time, when a scene
is freed through its context manager, on every ``evaluate_transform`` call, and at
interpreter exit after valid use (6 of 20 runs). Its allocator limits are accepted but
ignored. So ufbx runs only here, every list is materialised once, every array is copied
out at once, the process has a memory cap (``RLIMIT_AS``) and ends with ``os._exit``
before any teardown; the parent (:mod:`armature.fbx.scene`) turns any failure into one
line. The result goes back as an ``.npz`` (no pickle: the parent loads it with
``allow_pickle=False``).

usage: python -m armature.fbx._extract IN.fbx OUT.npz OPTIONS_JSON
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


#: Every object the binding hands out is kept here until ``os._exit``: freeing one of its
#: list wrappers (``del mesh.instances``-style) corrupted the heap in tests.
_HOLD: list = []


def H(obj):
    """Keep ``obj`` alive for the life of the process; returns it."""
    _HOLD.append(obj)
    return obj


def L(seq) -> list:
    """A binding list as a Python list, the list and its items held."""
    H(seq)
    return [H(seq[i]) for i in range(len(seq))]


def _axis(v) -> str:
    i = int(v)
    return _AXES[i] if 0 <= i < 6 else "unknown"


def _m44(m) -> np.ndarray:
    """ufbx's 3x4 affine matrix (stored as 4 column vectors) as a 4x4 float64 array."""
    c = np.array(H(m), dtype=np.float64, copy=True).reshape(4, 3)
    out = np.eye(4)
    out[:3, :] = c.T
    return out


def _fail(out: str, kind: str, message: str) -> None:
    np.savez(out, error=np.frombuffer(json.dumps({"kind": kind, "message": message}).encode(),
                                      dtype=np.uint8))


def extract(path: str, opts: dict) -> dict[str, np.ndarray]:
    import ufbx

    max_vertices = opts.get("max_vertices")
    max_faces = opts.get("max_faces")
    max_frames = opts.get("max_frames")
    want_geometry = opts.get("geometry", True)
    want_animation = opts.get("animation", True)
    scene = H(ufbx.load_file(path, ignore_geometry=not want_geometry,
                           ignore_animation=not want_animation, ignore_embedded=True,
                           load_external_files=False))
    st = H(scene.settings)
    axes = H(st.axes)
    md = H(scene.metadata)
    meta: dict = {
        "settings": {
            "unit_meters": float(st.unit_meters),
            "original_unit_meters": float(st.original_unit_meters),
            "right": _axis(axes.right), "up": _axis(axes.up), "front": _axis(axes.front),
            "original_up": _axis(st.original_axis_up),
            "fps": float(st.frames_per_second),
            "creator": str(md.creator), "version": int(md.version), "ascii": bool(md.ascii),
        },
    }
    arrays: dict[str, np.ndarray] = {}

    nodes = L(scene.nodes)
    index = {int(n.typed_id): i for i, n in enumerate(nodes)}
    names, parents, is_bone = [], [], []
    rest_world = np.zeros((len(nodes), 4, 4))
    for i, n in enumerate(nodes):
        names.append(str(n.name))
        p = H(n.parent)
        parents.append(index[int(p.typed_id)] if p is not None else -1)
        is_bone.append(H(n.bone) is not None)
        rest_world[i] = _m44(n.node_to_world)
    meta["nodes"] = {"names": names}
    arrays["node_parents"] = np.asarray(parents, dtype=np.int64)
    arrays["node_is_bone"] = np.asarray(is_bone, dtype=bool)
    arrays["node_rest_world"] = rest_world

    bind_world = np.full((len(nodes), 4, 4), np.nan)
    mesh_meta = []
    total_v = total_f = 0
    for k, mesh in enumerate(L(scene.meshes)):
        nv, nt = int(mesh.num_vertices), int(mesh.num_triangles)
        total_v += nv
        total_f += nt
        if max_vertices is not None and total_v > max_vertices:
            raise _Limit(f"{total_v:,} vertices exceed the limit of {max_vertices:,}")
        if max_faces is not None and total_f > max_faces:
            raise _Limit(f"{total_f:,} faces exceed the limit of {max_faces:,}")
        instances = L(mesh.instances)
        node = instances[0] if instances else None
        verts = np.array(H(mesh.vertices), dtype=np.float64, copy=True).reshape(-1, 3)
        idx = np.array(H(mesh.vertex_indices), dtype=np.int64, copy=True)
        faces = np.array(H(mesh.faces), dtype=np.int64, copy=True).reshape(-1, 2)
        skins = L(mesh.skin_deformers)
        mesh_bind = None
        clusters = []
        for skin in skins:
            for c in L(skin.clusters):
                bone = H(c.bone_node)
                g2b = _m44(c.geometry_to_bone)
                b2w = _m44(c.bind_to_world)
                if bone is not None:
                    j = index[int(bone.typed_id)]
                    bind_world[j] = b2w
                    clusters.append(j)
                if mesh_bind is None:
                    mesh_bind = b2w @ g2b  # geometry -> world at bind time
        arrays[f"mesh{k}_vertices"] = verts
        arrays[f"mesh{k}_indices"] = idx
        arrays[f"mesh{k}_faces"] = faces
        arrays[f"mesh{k}_geometry_to_world"] = (_m44(node.geometry_to_world) if node is not None
                                                else np.eye(4))
        if mesh_bind is not None:
            arrays[f"mesh{k}_bind"] = mesh_bind
        mesh_meta.append({"name": str(mesh.name) or (str(node.name) if node else f"mesh{k}"),
                          "node": str(node.name) if node is not None else "",
                          "skinned": mesh_bind is not None,
                          "clusters": len(clusters)})
    meta["meshes"] = mesh_meta
    arrays["node_bind_world"] = bind_world

    takes = []
    stacks = L(scene.anim_stacks) if want_animation else []
    curves = L(scene.anim_curves) if want_animation else []
    key_end = max((float(c.max_time) for c in curves if len(H(c.keyframes))), default=None)
    key_begin = min((float(c.min_time) for c in curves if len(H(c.keyframes))), default=None)
    for st_ in stacks:
        takes.append({"name": str(st_.name), "begin": float(st_.time_begin),
                      "end": float(st_.time_end)})
    meta["takes"] = takes
    meta["curves"] = len(curves)
    meta["keyed_curves"] = sum(1 for c in curves if len(H(c.keyframes)))
    take = opts.get("take")
    if want_animation and stacks and opts.get("sample", False):
        pick = 0
        if take is not None:
            found = [i for i, t in enumerate(takes) if t["name"] == take]
            if not found:
                raise _Input(f"no take named {take!r} (takes: "
                             f"{', '.join(t['name'] for t in takes)})")
            pick = found[0]
        stack = stacks[pick]
        fps = float(opts.get("fps") or st.frames_per_second or 30.0)
        begin, end = float(stack.time_begin), float(stack.time_end)
        # a take's LocalStop may end a frame before its curves do: sample every key
        if key_end is not None and len(stacks) == 1:
            begin, end = min(begin, key_begin), max(end, key_end)
        span = (end - begin) * fps
        if not np.isfinite(span) or span > 2**53:
            raise _Limit(f"the take's {end - begin:g} s at {fps:g} fps is no frame count")
        n = int(np.floor(span + 1e-6)) + 1
        if max_frames is not None and n > max_frames:
            raise _Limit(f"{n:,} frames exceed the limit of {max_frames:,}")
        max_cells = opts.get("max_node_frames")
        if max_cells is not None and n * len(nodes) > max_cells:  # take_world: 128 B each
            raise _Limit(f"{n:,} frames of {len(nodes):,} nodes ({n * len(nodes):,} node "
                         f"frames) exceed the limit of {max_cells:,}")
        world = np.zeros((n, len(nodes), 4, 4))
        anim = H(stack.anim)
        for f in range(n):
            ev = H(ufbx.evaluate_scene(scene, anim, begin + f / fps))
            for i, node in enumerate(L(ev.nodes)):
                world[f, i] = _m44(node.node_to_world)
        arrays["take_world"] = world
        meta["sampled"] = {"take": takes[pick]["name"], "fps": fps, "begin": begin,
                           "frames": n}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    return arrays


class _Limit(Exception):
    pass


class _Input(Exception):
    pass


def main(argv: list[str]) -> None:
    path, out, opts = argv[0], argv[1], json.loads(argv[2])
    mem = opts.get("max_memory")
    if mem:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (int(mem), int(mem)))
    try:
        arrays = extract(path, opts)
    except _Limit as e:
        _fail(out, "limit", str(e))
    except _Input as e:
        _fail(out, "input", str(e))
    except MemoryError:
        _fail(out, "limit", f"reading it needs more than {int(mem) >> 20:,} MB of memory"
              if mem else "out of memory")
    except Exception as e:  # ufbx's errors: UnknownError('Failed to load'), Truncated...
        msg = str(e).strip() or type(e).__name__
        _fail(out, "input", f"not a readable FBX file ({msg})")
    else:
        np.savez(out, **arrays)
    sys.stdout.flush()
    os._exit(0)  # no interpreter teardown: the binding may crash in it


if __name__ == "__main__":
    main(sys.argv[1:])
