"""A quick look without a 3D tool: the mesh, its curve skeleton and the joints, drawn from
the front and from the character's left side (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

import numpy as np

from armature.skeleton.placement import END_SITES, JOINTS, PARENTS


def draw_preview(path, vertices, curve, joints: dict, end_sites: dict, up, forward,
                 *, title: str = "") -> None:
    """Write a PNG to ``path`` (atomically). Axes: front view = (left, up) seen from the
    front (the character's left on the image's right), side view = (forward, up) seen
    from the character's left. Mesh vertices grey, curve skeleton blue, joints red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armature.fileio import atomic_output

    up = np.asarray(up, float)
    fw = np.asarray(forward, float)
    left = np.cross(up, fw)
    V = np.asarray(vertices, float)
    nodes = np.asarray(curve.nodes, float)
    edges = np.asarray(curve.edges, int).reshape(-1, 2)
    J = {k: np.asarray(v, float) for k, v in joints.items()}
    views = [("front", left, up), ("side (from its left)", -fw, up)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 6.5), dpi=100)
    step = max(1, len(V) // 15000)
    for ax, (name, hx, hy) in zip(axes, views, strict=True):
        ax.scatter(V[::step] @ hx, V[::step] @ hy, s=0.3, c="0.75", linewidths=0)
        if len(edges):
            seg = nodes[edges]
            for a, b in seg:
                ax.plot([a @ hx, b @ hx], [a @ hy, b @ hy], color="tab:blue", lw=0.8)
        for j in JOINTS:
            p = PARENTS[j]
            if p is not None:
                ax.plot([J[p] @ hx, J[j] @ hx], [J[p] @ hy, J[j] @ hy], color="k", lw=1.5)
        for j, e in END_SITES.items():
            if e in end_sites:
                q = np.asarray(end_sites[e], float)
                ax.plot([J[j] @ hx, q @ hx], [J[j] @ hy, q @ hy], color="0.3", lw=1, ls=":")
        P = np.array([J[j] for j in JOINTS])
        colors = ["tab:green" if j.startswith("Left") else "tab:red" if j.startswith("Right")
                  else "tab:orange" for j in JOINTS]
        ax.scatter(P @ hx, P @ hy, s=18, c=colors, zorder=5)
        ax.set_aspect("equal")
        ax.set_title(name)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title or "armature skeleton (green = left, red = right)")
    fig.tight_layout()
    with atomic_output(path, "wb") as f:
        fig.savefig(f, format="png")
    plt.close(fig)
