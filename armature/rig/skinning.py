"""Linear blend skinning: pose a bound mesh with global joint transforms.

The bind pose is the skeleton's rest pose (all rotations zero), whose global joint
transforms are pure translations ``T(rest[j])``; so joint ``j``'s skinning transform at a
frame is ``G_j · T(-rest[j])`` and a vertex moves to
``Σ_k w_k (R_jk (v - rest_jk) + p_jk)`` — what a glTF viewer does with our inverse bind
matrices.
"""

from __future__ import annotations

import numpy as np


def pose_vertices(vertices, indices, weights, rest_positions, global_rotations, global_positions):
    """Skinned vertex positions.

    vertices (V, 3) in bind pose; indices, weights (V, K) from :func:`skin_weights`;
    rest_positions (J, 3) global rest joint positions; global_rotations (..., J, 4) global
    joint rotations as quaternions (x, y, z, w); global_positions (..., J, 3) global joint
    positions (e.g. from :func:`armature.bvh.forward_kinematics`). Leading dimensions (a
    frame axis) are broadcast. Returns (..., V, 3).
    """
    from scipy.spatial.transform import Rotation

    v = np.asarray(vertices, dtype=np.float64)
    idx = np.asarray(indices)
    w = np.asarray(weights, dtype=np.float64)
    q = np.asarray(global_rotations, dtype=np.float64)
    p = np.asarray(global_positions, dtype=np.float64)
    lead = q.shape[:-2]
    J = q.shape[-2]
    mats = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(*lead, J, 3, 3)
    local = v[:, None, :] - np.asarray(rest_positions, dtype=np.float64)[idx]  # (V, K, 3)
    moved = np.einsum("...vkab,vkb->...vka", mats[..., idx, :, :], local) + p[..., idx, :]
    return np.einsum("vk,...vka->...va", w, moved)
