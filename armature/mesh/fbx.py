"""FBX meshes: a skinned character in its bind pose, in the coordinates its vertices are stored in.

As for a skinned glTF's POSITION, the mesh space is the (first) skinned Geometry's
``Vertices`` as stored — no node transform, geometric transform, unit or axis conversion
applied — so a skeleton made from it overlays the mesh as stored. Other skinned meshes
of the file are brought into that space through their bind matrices (geometry → scene
at bind time, from the skin clusters: the Pose node can disagree with them, and the node
rest pose may be a posed frame). Unskinned meshes are left out when the file has a
skinned one (eyes, props); a file without skin gives all its meshes, placed by their
node transforms into the first one's space. The file's units and axes are reported on
:attr:`Mesh.frame`, never applied.
"""

from __future__ import annotations

import numpy as np

from armature.errors import InputFormatError
from armature.mesh.model import SourceFrame


def read_fbx_mesh(where: str, path, *, max_vertices=None, max_faces=None, max_bytes=None):
    """``(vertices, faces, parts, pieces, frame)`` of the FBX file at ``path``."""
    from armature.fbx.scene import read_fbx

    scene = read_fbx(path, animation=False, max_vertices=max_vertices, max_faces=max_faces,
                     max_bytes=max_bytes)
    meshes = [m for m in scene.meshes if len(m.faces)]
    if not meshes:
        raise InputFormatError(f"{where}: the FBX file holds no polygon mesh"
                               + (" (an animation clip without skin?)" if scene.takes else ""))
    skinned = [m for m in meshes if m.skinned]
    use = skinned or meshes
    ref = use[0].bind if skinned else use[0].geometry_to_world
    try:
        to_ref = np.linalg.inv(ref)
    except np.linalg.LinAlgError:
        raise InputFormatError(f"{where}: mesh {use[0].name!r} has a singular "
                               "bind/node matrix") from None
    pieces = []
    for m in use:
        mat = m.bind if skinned else m.geometry_to_world
        rel = to_ref @ mat
        v = m.vertices
        if not np.allclose(rel, np.eye(4), atol=1e-9):
            v = v @ rel[:3, :3].T + rel[:3, 3]
        pieces.append((m.name or m.node, v, m.faces))
    from armature.mesh.io import _concat

    v, f, parts = _concat(where, pieces)
    frame = _frame(scene, ref, skinned=bool(skinned), used=[m.name for m in use],
                   left_out=[m.name for m in meshes if m not in use])
    remember_frame(path, frame)
    return v, f, parts, len(use), frame


def _frame(scene, ref: np.ndarray, *, skinned: bool, used: list, left_out: list) -> SourceFrame:
    m = scene.settings.to_metres_y_up() @ ref
    lin = m[:3, :3]
    unit = float(np.cbrt(abs(np.linalg.det(lin)))) if np.linalg.det(lin) else 0.0
    up_mesh = lin.T @ np.array([0.0, 1.0, 0.0])  # the mesh direction that becomes +Y
    k = int(np.argmax(np.abs(up_mesh)))
    up = ("+" if up_mesh[k] > 0 else "-") + "xyz"[k]
    report = {"format": "fbx", "fbx": scene.settings.as_report(),
              "space": "skinned geometry as stored (bind pose)" if skinned
                       else "first mesh's geometry as stored",
              "meshes": used}
    if left_out:
        report["left_out"] = left_out
    return SourceFrame(to_metres_y_up=m, up=up, unit_meters=unit, report=report)


#: Frames of the FBX files read lately, keyed by (resolved path, size, mtime): the skeleton
#: pipeline returns no mesh, and its report wants the frame without reading the file again.
_FRAMES: dict[tuple, SourceFrame] = {}


def _key(path) -> tuple:
    from pathlib import Path

    p = Path(path).resolve()
    st = p.stat()
    return (str(p), st.st_size, st.st_mtime_ns)


def remember_frame(path, frame: SourceFrame) -> None:
    if len(_FRAMES) > 64:
        _FRAMES.clear()
    _FRAMES[_key(path)] = frame


def source_frame_report(path) -> dict:
    """The unit and axis settings of the FBX mesh at ``path`` (:attr:`Mesh.frame`), for
    reports: from the last :func:`read_fbx_mesh` of the same unchanged file, else read."""
    frame = _FRAMES.get(_key(path))
    if frame is None:
        from armature.mesh.io import load_mesh

        frame = load_mesh(path).frame
    return frame.as_report() if frame is not None else {}
