"""An FBX take (Mixamo clip, mocap) as a BVH :class:`~armature.bvh.Motion`.

The skeleton is the file's bone (LimbNode) tree; bones whose roots are apart are joined
through their nearest common ancestor node (e.g. a ``Root`` null above ``Hips`` and IK
controls). Its rest pose (the BVH OFFSETs, every rotation zero) is the bind pose where
the skin clusters give one (a joint without a cluster keeps its node-rest offset from
its parent), else the node rest pose. Each frame is the take evaluated by the reader
(every FBX transform rule: pivots, pre/post rotations, inherit types), as world
matrices; scale is taken out and each joint's rotation is its world rotation relative
to its rest world rotation, so the BVH's forward kinematics reproduce every joint's
world position (to rounding; a bone whose length changes over the take gets position
channels). Output axes: Y up, right-handed (+Z front, the FBX scene's front), in
``units`` (cm by default, like the Kinect conversions) converted from the file's
UnitScaleFactor; the take keeps the file's placement (root motion and all).
"""

from __future__ import annotations

import os
import re

import numpy as np

from armature.bvh.model import Motion, Skeleton
from armature.bvh.ops import depth_first_order
from armature.errors import ArmatureError, InputFormatError
from armature.limits import check_fps

UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Default limit on sampled frames (a 10-minute take at 120 fps).
MAX_FRAMES = 72_000
ROTATION_ORDER = ("Zrotation", "Xrotation", "Yrotation")


def read_fbx_motion(
    path: str | os.PathLike,
    *,
    take: str | None = None,
    fps: float | None = None,
    units: str = "cm",
    max_frames: int | None = MAX_FRAMES,
    max_bytes: int | None = None,
    max_vertices: int | None = None,
    max_faces: int | None = None,
) -> tuple[Motion, dict]:
    """The take ``take`` (default: the first) of the FBX file at ``path`` as a Motion,
    sampled at ``fps`` (default: the file's frame rate), and a JSON-able report.

    Raises InputFormatError (no skeleton, no take, unreadable), LimitExceededError."""
    from armature.fbx.scene import axes_matrix, read_fbx

    where = str(path)
    if units not in UNITS_M:
        raise InputFormatError(f"units: {units!r} is not one of {', '.join(UNITS_M)}")
    if fps is not None:
        try:
            check_fps(fps)
        except ArmatureError as e:
            raise InputFormatError(f"{path}: {e}") from None
    scene = read_fbx(path, sample=True, take=take, fps=fps, max_frames=max_frames,
                     max_bytes=max_bytes, max_vertices=max_vertices, max_faces=max_faces)
    if not scene.node_is_bone.any():
        raise InputFormatError(f"{where}: the FBX file has no skeleton (no bones)")
    if scene.take_world is None:
        raise InputFormatError(f"{where}: the FBX file has no animation take")
    if scene.keyed_curves == 0:
        raise InputFormatError(f"{where}: take {scene.sampled['take']!r} animates nothing "
                               "(no animation curves: a still pose)")
    joints, parents, dropped = _joint_tree(scene)
    st = scene.settings
    conv = np.eye(4)
    conv[:3, :3] = (st.unit_meters / UNITS_M[units]) * axes_matrix(st.right, st.up, st.front)

    rest_world = conv @ _rest_world(scene, joints, parents)         # (J, 4, 4)
    world = conv @ scene.take_world[:, joints]                       # (F, J, 4, 4)
    bad = ~np.isfinite(world).all(axis=(2, 3))
    if bad.any() or not np.isfinite(rest_world).all():
        f, j = (np.argwhere(bad)[0] if bad.any()
                else (0, int(np.argwhere(~np.isfinite(rest_world).all(axis=(1, 2)))[0, 0])))
        raise InputFormatError(f"{where}: bone {scene.node_names[joints[j]]!r} has a non-finite "
                               f"transform" + (f" at frame {int(f)}" if bad.any() else " at rest"))
    R0 = _rotation_part(rest_world[:, :3, :3])
    R = _rotation_part(world[..., :3, :3])
    P0, P = rest_world[:, :3, 3], world[..., :3, 3]
    Q = R @ np.swapaxes(R0, -1, -2)[None]                            # world rotation vs rest
    F, J = Q.shape[:2]
    rot_local = Q.copy()
    trans = np.empty((F, J, 3))
    offsets = np.empty((J, 3))
    for j in range(J):
        p = parents[j]
        if p < 0:
            offsets[j] = P0[j]
            trans[:, j] = P[:, j]
        else:
            offsets[j] = P0[j] - P0[p]
            rot_local[:, j] = np.swapaxes(Q[:, p], -1, -2) @ Q[:, j]
            trans[:, j] = np.einsum("fba,fb->fa", Q[:, p], P[:, j] - P[:, p])
    size = max(float(np.ptp(P0, axis=0).max()), 1e-9)
    moving = [j for j in range(J) if parents[j] >= 0
              and np.abs(trans[:, j] - offsets[j]).max() > 1e-5 * size]
    channels = []
    for j in range(J):
        pos = parents[j] < 0 or j in moving
        channels.append((("Xposition", "Yposition", "Zposition") if pos else ()) + ROTATION_ORDER)
        if not pos:
            trans[:, j] = offsets[j]
    names = _bvh_names([scene.node_names[n] for n in joints])
    skel = Skeleton(names=names, parents=parents, offsets=offsets, channels=channels)
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(rot_local.reshape(-1, 3, 3)).as_quat().reshape(F, J, 4)
    sampled = scene.sampled
    motion = Motion(skeleton=skel, frame_time=1.0 / sampled["fps"], rotations=quat,
                    translations=trans)
    has_bind = ~np.isnan(scene.node_bind_world[joints, 0, 0])
    report = {
        "format": "fbx", "source": where, "take": sampled["take"],
        "takes": [t["name"] for t in scene.takes], "fps": sampled["fps"],
        "frames": int(F), "start_s": sampled["begin"], "joints": int(J), "units": units,
        "scale_to_units": float(st.unit_meters / UNITS_M[units]),
        "rest_pose": ("bind pose (skin clusters)" if has_bind.all()
                      else "bind pose where skinned, node rest elsewhere" if has_bind.any()
                      else "node rest pose"),
        "axes": "Y up, right-handed (+Z front)", "fbx": st.as_report(),
        "position_channels": [names[j] for j in range(J) if len(channels[j]) == 6],
    }
    if dropped:
        report["bones_left_out"] = dropped
    return motion, report


def _joint_tree(scene) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Node indices of the joints in depth-first order, their parents (joint indices) and
    the names of bones left out (a second skeleton with no common ancestor)."""
    par = scene.node_parents
    bone = scene.node_is_bone.copy()
    n = len(par)

    def ancestors(i):
        out = []
        while par[i] >= 0:
            i = int(par[i])
            out.append(i)
        return out

    def top_bones():
        return [i for i in range(n) if bone[i] and not any(bone[a] for a in ancestors(i))]

    roots = top_bones()
    dropped: list[str] = []
    if len(roots) > 1:
        chains = [[r, *ancestors(r)] for r in roots]
        common = set(chains[0]).intersection(*map(set, chains[1:]))
        lca = next((a for a in chains[0] if a in common), None)
        if lca is not None and par[lca] >= 0:  # a real node (not the scene root): join there
            for ch in chains:
                for a in ch:
                    if a == lca:
                        break
                    bone[a] = True
            bone[lca] = True
        else:  # separate skeletons: keep the biggest
            sizes = [sum(1 for i in range(n) if bone[i] and (i == r or r in ancestors(i)))
                     for r in roots]
            keep = roots[int(np.argmax(sizes))]
            for i in range(n):
                if bone[i] and i != keep and keep not in ancestors(i):
                    bone[i] = False
                    dropped.append(scene.node_names[i])
    nodes = np.flatnonzero(bone)
    pos = {int(x): k for k, x in enumerate(nodes)}
    jpar = np.array([next((pos[a] for a in ancestors(int(x)) if a in pos), -1) for x in nodes])
    order = depth_first_order(jpar)
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    parents = np.array([inv[jpar[o]] if jpar[o] >= 0 else -1 for o in order], dtype=np.int64)
    return nodes[order], parents, dropped


def _rest_world(scene, joints, parents) -> np.ndarray:
    """(J, 4, 4) rest world matrices: the bind matrix where there is one, else the node
    rest transform relative to the parent carried from the parent's rest."""
    bind = scene.node_bind_world[joints]
    node = scene.node_rest_world[joints]
    out = np.empty_like(node)
    for j in range(len(joints)):
        if not np.isnan(bind[j, 0, 0]):
            out[j] = bind[j]
        elif parents[j] >= 0:
            p = parents[j]
            out[j] = out[p] @ np.linalg.inv(node[p]) @ node[j]
        else:
            out[j] = node[j]
    return out


def _rotation_part(m: np.ndarray) -> np.ndarray:
    """The rotations of (…, 3, 3) linear maps (scale and shear removed: polar decomposition)."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    flip = np.linalg.det(r) < 0  # a mirroring scale: keep a proper rotation
    if flip.any():
        u[flip, :, -1] *= -1
        r = u @ vt
    return r


def _bvh_names(names: list[str]) -> list[str]:
    """Names a BVH file can hold (no whitespace), unique."""
    out, seen = [], set()
    for k, name in enumerate(names):
        s = re.sub(r"\s+", "_", name.strip()) or f"joint{k}"
        base, i = s, 1
        while s in seen:
            i += 1
            s = f"{base}_{i}"
        seen.add(s)
        out.append(s)
    return out
