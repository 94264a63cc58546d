"""Synthetic curve skeletons for the skeleton tests: polylines along known bone axes.

``bone_curve(joints, vertices, height)`` samples the canonical bones (torso chain,
arms from the chest, legs from the hips, like the junctions a contraction-based curve
skeleton has), adds node noise and optional spurs (fingers, toes), and maps every surface
vertex to its nearest node — the shape of a CurveSkeleton without running issue 4's code.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.spatial import cKDTree

CHAINS = [
    ["Hips", "Spine", "Chest", "Neck", "Head", "HeadTop"],
    ["Chest", "LeftShoulder", "LeftElbow", "LeftWrist", "LeftHandTip"],
    ["Chest", "RightShoulder", "RightElbow", "RightWrist", "RightHandTip"],
    ["Hips", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToeTip"],
    ["Hips", "RightHip", "RightKnee", "RightAnkle", "RightToeTip"],
]
# a contraction skeleton stops about one radius short of each tip
TIP_SHORTEN = {"HeadTop": 0.06, "LeftHandTip": 0.02, "RightHandTip": 0.02,
               "LeftToeTip": 0.02, "RightToeTip": 0.02}


def bone_curve(joints: dict, vertices: np.ndarray, height: float, *, rng=None,
               noise: float = 0.003, spurs: int = 3, spacing: float = 0.015,
               headless: bool = False):
    """A CurveSkeleton-like namespace (nodes, edges, radius, vertex_node, stats).

    headless: stop the torso chain at the chest (a curve skeleton that lost the head
    branch: four extremities)."""
    rng = rng or np.random.default_rng(0)
    nodes: list[np.ndarray] = []
    edges: list[tuple[int, int]] = []
    index: dict[str, int] = {}

    def node(p):
        nodes.append(np.asarray(p, float))
        return len(nodes) - 1

    chains = [CHAINS[0][:3]] + CHAINS[1:] if headless else CHAINS
    for chain in chains:
        if chain[0] not in index:
            index[chain[0]] = node(joints[chain[0]])
        prev = index[chain[0]]
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            pa, pb = np.asarray(joints[a], float), np.asarray(joints[b], float)
            if b in TIP_SHORTEN:
                pb = pb - TIP_SHORTEN[b] * height * (pb - pa) / np.linalg.norm(pb - pa)
            k = max(1, int(np.linalg.norm(pb - pa) / (spacing * height)))
            for t in np.linspace(0, 1, k + 1)[1:]:
                cur = node(pa + t * (pb - pa) + rng.normal(0, noise * height, 3))
                edges.append((prev, cur))
                prev = cur
            index[b] = prev
    # spurs: short side branches near the hands and feet (fingers, toes)
    for tip in ("LeftHandTip", "RightHandTip", "LeftToeTip", "RightToeTip")[: 4 if spurs else 0]:
        base = index[tip]
        for _ in range(spurs):
            d = rng.normal(0, 1, 3)
            d /= np.linalg.norm(d)
            prev = base
            for s in (0.012, 0.024, 0.035):
                cur = node(nodes[base] + s * height * d)
                edges.append((prev, cur))
                prev = cur
    N = np.array(nodes)
    _, vnode = cKDTree(N).query(vertices)
    radius = np.full(len(N), 0.03 * height)
    return SimpleNamespace(nodes=N, edges=np.array(edges), radius=radius,
                           vertex_node=vnode.astype(np.int64), stats={"synthetic": True})
