"""The contraction proxy: one closed, manifold surface of a working size, from any input.

Steps, in a size-normalised frame (unit bounding-box diagonal) so absolute tolerances
mean the same thing for a mesh in millimetres or metres:

1. merge duplicate / coincident vertices, drop duplicate, degenerate and unreferenced
   elements (:func:`clean_mesh`, numpy);
2. when the result is open, non-manifold or in several pieces (most game characters),
   rebuild one closed envelope (:func:`envelope_field`: rasterise, dilate, fill, smoothed
   indicator; :func:`envelope_surface`: marching cubes) and keep its largest shell (the outer envelope);
3. decimate (quadric edge collapse, topology kept) to about ``target_vertices``.
   (:func:`_decimate`: fast-simplification, checked, else pymeshlab; an envelope that
   fast-simplification cannot decimate cleanly is decimated by pymeshlab from its
   coarser sampling, :func:`_decimate_envelope_carefully`).

The proxy is returned in the INPUT mesh's coordinates and units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from armature.errors import InputFormatError
from armature.mesh.arrays import unique_ints, used_vertices
from armature.mesh.model import Mesh

#: Cell of the volumetric envelope, as a fraction of the bounding-box diagonal
#: (about 0.8 % of a standing human's height: fingers fuse, limbs stay apart).
ENVELOPE_CELL = 0.005
#: Dilation of the rasterised surface, in cells (seals cracks and open seams; 1.5 made
#: spurious tunnels on the Quaternius and Robot characters).
ENVELOPE_OFFSET_CELLS = 1.0


@dataclass(frozen=True)
class Proxy:
    """A closed manifold proxy of a mesh, input coordinates and units.

    enveloped: True when the surface was rebuilt as a volumetric envelope (input open,
    non-manifold or multi-piece). genus: of the proxy (0 for a body without handles).
    stats: timings (s) and counts of each step.
    """

    vertices: np.ndarray
    faces: np.ndarray
    enveloped: bool
    genus: int
    stats: dict = field(default_factory=dict)
    #: what it was decimated from (:class:`ProxyBase`), for another proxy of the same mesh
    base: ProxyBase | None = field(default=None, repr=False, compare=False)


def vertex_components(n: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """(count, label per vertex) of the connected pieces of ``n`` vertices joined by the
    ``faces`` through shared vertices (an unused vertex is a piece of its own)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    count, label = connected_components(g, directed=False)
    return int(count), label


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected piece (by face adjacency through shared vertices) with the most faces."""
    n = len(vertices)
    _, label = vertex_components(n, faces)
    face_label = label[faces[:, 0]]
    best = np.bincount(face_label).argmax()
    keep = faces[face_label == best]
    used = used_vertices(keep)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[keep]


def surface_samples(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle, no two neighbours farther apart than ``spacing``.

    A barycentric lattice per triangle (k subdivisions along the longest edge), grouped
    by k so the work is vectorised: deterministic and without the gaps of random sampling.
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    longest = np.max(
        [np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)],
        axis=0,
    )
    k = np.maximum(np.ceil(longest / spacing).astype(np.int64), 1)
    out = [vertices]
    for kk in np.unique(k):
        sel = k == kk
        i, j = np.meshgrid(np.arange(kk + 1), np.arange(kk + 1), indexing="ij")
        m = (i + j) <= kk
        u, w = i[m] / kk, j[m] / kk  # barycentric weights of b and c
        pa, pb, pc = a[sel], b[sel], c[sel]
        pts = pa[:, None] + u[None, :, None] * (pb - pa)[:, None] + w[None, :, None] * (pc - pa)[:, None]
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


@dataclass(frozen=True)
class EnvelopeField:
    """The blurred solid indicator of :func:`envelope_field` on its grid of ``cell``."""

    values: np.ndarray
    origin: np.ndarray
    cell: float


def envelope_field(vertices: np.ndarray, faces: np.ndarray, cell: float,
                   offset_cells: float = 1.0) -> EnvelopeField:
    """The solid around any triangle soup (open, multi-piece, ...), for one closed,
    manifold envelope (:func:`envelope_surface`).

    The surface is rasterised into voxels of ``cell`` (input units), dilated by
    ``offset_cells`` voxels to seal cracks and open seams, its cavities are filled, and
    the solid's indicator is blurred (Gaussian, 0.8 cell); its surface at 1/2 lies about
    one cell outside the input. Why not pymeshlab's ``generate_resampled_uniform_mesh``:
    on the 70-piece Quaternius character it took 1.0-2.6 s here (cells of 0.8-0.5 % of
    the diagonal), this scipy.ndimage version 0.1-0.2 s for the same kind of envelope.
    """
    from scipy import ndimage

    pts = surface_samples(vertices, faces, 0.5 * cell)
    pad = int(np.ceil(offset_cells)) + 4
    origin = pts.min(axis=0) - pad * cell
    idx = np.floor((pts - origin) / cell).astype(np.int64)
    shape = tuple(idx.max(axis=0) + pad + 1)
    occ = np.zeros(shape, dtype=bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    r = max(int(round(offset_cells)), 1)
    ball = ndimage.generate_binary_structure(3, 1)
    shell = ndimage.binary_dilation(occ, structure=ball, iterations=r)
    # Fill the cavities: everything but the empty region connected to the grid's border.
    # The same as ndimage.binary_fill_holes (6-connected background), but one labelling
    # pass instead of a dilation iterated to convergence (36 ms -> ~8 ms on Quaternius).
    # The padding leaves every border voxel empty, so the outside is the label of a corner.
    labels, _ = ndimage.label(~shell, structure=ball)
    solid = labels != labels[0, 0, 0]
    # A blurred indicator is smooth enough for marching cubes and ~10x cheaper than a
    # Euclidean distance transform of the whole grid.
    return EnvelopeField(ndimage.gaussian_filter(solid.astype(np.float32), sigma=0.8),
                         origin, float(cell))


def envelope_surface(env: EnvelopeField, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The largest shell of ``env`` at 1/2 (marching cubes sampling every ``step``
    cells: 2 gives about a quarter of the triangles), facing outward."""
    from skimage.measure import marching_cubes

    c = env.cell
    mv, mf, _, _ = marching_cubes(env.values, level=0.5, spacing=(c, c, c), step_size=step)
    mv = mv.astype(np.float64) + env.origin
    mf = mf.astype(np.int64)
    if len(mf) == 0:
        return mv, mf
    mv, mf = largest_component(mv, mf)
    if signed_volume(mv, mf) < 0:
        mf = mf[:, ::-1].copy()
    return mv, mf


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume (positive for outward-facing triangles), input units cubed."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _edge_keys(f: np.ndarray) -> np.ndarray:
    """One int64 per undirected edge of the faces (1D keys: np.unique(axis=0) is ~10x slower)."""
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    # min/max instead of np.sort(axis=1): the same keys, ~5x faster on (3F, 2)
    return np.minimum(a, b) * (int(f.max()) + 1) + np.maximum(a, b)


def _euler(v: np.ndarray, f: np.ndarray) -> int:
    return len(used_vertices(f)) - len(unique_ints(_edge_keys(f))) + len(f)


def _closed_manifold(f: np.ndarray) -> bool:
    """Closed, edge-manifold and consistently oriented: every undirected edge is used
    exactly twice and no directed edge twice (so the two uses run in opposite ways)."""
    if len(f) == 0:
        return False
    n = int(f.max()) + 1
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    if len(unique_ints(d[:, 0] * n + d[:, 1])) != len(d):
        return False
    _, count = np.unique(_edge_keys(f), return_counts=True)
    return bool((count == 2).all())


def _face_components(f: np.ndarray) -> int:
    """Pieces connected through shared edges (a pinch vertex does not connect)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    k = _edge_keys(f)
    fid = np.tile(np.arange(len(f)), 3)
    order = np.argsort(k, kind="stable")
    k, fid = k[order], fid[order]
    same = k[1:] == k[:-1]
    a, b = fid[:-1][same], fid[1:][same]
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(f), len(f)))
    return int(connected_components(g, directed=False)[0])


def _decimate(v: np.ndarray, f: np.ndarray, target_vertices: int):
    """Quadric decimation of a closed mesh to ~target_vertices keeping the topology.

    fast-simplification (Fast-Quadric-Mesh-Simplification, MIT) first: 0.06 s against
    pymeshlab's 0.6-0.8 s on MakeHuman's 27k faces here; it does not promise to keep the
    topology, so its result is checked (:func:`_fast_decimate`) and pymeshlab's
    topology-preserving collapse is the fallback. (Envelopes, whose tiny tunnels are
    artefacts and may close: :func:`prepare_proxy`.)
    """
    return (_fast_decimate(v, f, target_vertices, keep_genus=True)
            or _pymeshlab_decimate(v, f, target_vertices))


def _target_faces(target_vertices: int) -> int:
    return max(int(2 * target_vertices) - 4, 8)


def _fast_decimate(v: np.ndarray, f: np.ndarray, target_vertices: int, *, keep_genus: bool):
    """fast-simplification's decimation, or None when its result is not closed, oriented,
    one piece, of an even Euler characteristic (no pinched vertex) and, with
    ``keep_genus``, of the input's genus (or the package is missing)."""
    try:
        import fast_simplification
    except ImportError:
        return None
    # It has absolute internal tolerances: at unit diagonal it produced non-manifold
    # results on MakeHuman and the Robot; at diagonal 100 it did not.
    v2, f2 = fast_simplification.simplify(
        (v * 100.0).astype(np.float32),
        f.astype(np.int32),
        target_reduction=1.0 - _target_faces(target_vertices) / len(f),
    )
    v2, f2 = np.asarray(v2, dtype=np.float64) / 100.0, np.asarray(f2, dtype=np.int64)
    used = used_vertices(f2)
    if len(used) != len(v2):
        remap = np.full(len(v2), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        v2, f2 = v2[used], remap[f2]
    if (
        len(f2)
        and _closed_manifold(f2)
        and (not keep_genus or (chi2 := _euler(v2, f2)) == _euler(v, f))
        and _face_components(f2) == 1
        and (chi2 if keep_genus else _euler(v2, f2)) % 2 == 0
    ):
        return v2, f2, "fast-simplification"
    return None


def _pymeshlab_decimate(v: np.ndarray, f: np.ndarray, target_vertices: int):
    """pymeshlab's topology-preserving quadric edge collapse (~13 us a triangle here)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=_target_faces(target_vertices),
        qualitythr=0.5,
        preservetopology=True,
        preserveboundary=True,
        optimalplacement=True,
        planarquadric=True,
        autoclean=True,
    )
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    m.compact()
    return (
        np.ascontiguousarray(m.vertex_matrix(), dtype=np.float64),
        np.ascontiguousarray(m.face_matrix(), dtype=np.int64),
        "pymeshlab",
    )


def clean_mesh(v: np.ndarray, f: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tol`` (grid snapping), drop degenerate, duplicate
    and unreferenced elements. numpy only: pymeshlab's filters did the same but its
    import alone costs ~0.2 s of process start."""
    q = np.round(v / tol).astype(np.int64)
    q -= q.min(axis=0)
    span = q.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 9e18:  # one int64 key per vertex
        key = (q[:, 0] * span[1] + q[:, 1]) * span[2] + q[:, 2]
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    else:
        _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
    v = v[first]
    f = inv.reshape(-1)[f]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[ok]
    a, b, c = (v[f[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    f = f[area2 > tol * tol]
    fs = np.sort(f, axis=1)
    n = int(f.max()) + 1 if len(f) else 1
    if float(n) ** 3 < 9e18:
        _, keep = np.unique((fs[:, 0] * n + fs[:, 1]) * n + fs[:, 2], return_index=True)
    else:
        _, keep = np.unique(fs, axis=0, return_index=True)
    f = f[np.sort(keep)]
    used = used_vertices(f)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[f]


def topology(f: np.ndarray) -> dict:
    """Boundary / non-manifold edge counts, components and Euler characteristic."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)  # np.sort(axis=1) of the pairs, faster
    n = int(f.max()) + 1 if len(f) else 0
    _, count = np.unique(lo * n + hi, return_counts=True)
    g = coo_matrix((np.ones(len(lo)), (lo, hi)), shape=(n, n))
    n_used = len(used_vertices(f))
    comps = int(connected_components(g, directed=False)[0]) - (n - n_used)
    return {
        "boundary_edges": int((count == 1).sum()),
        "non_manifold_edges": int((count > 2).sum()),
        "components": comps,
        "oriented": _closed_manifold(f) if (count == 2).all() else False,
        "euler": int(n_used - len(count) + len(f)),
    }


#: Marching-cubes sampling (cells) of the envelope pymeshlab decimates when
#: fast-simplification's result fails its check (see _decimate_envelope_carefully).
COARSE_ENVELOPE_STEP = 2


def _decimate_envelope_carefully(env: EnvelopeField, v: np.ndarray, f: np.ndarray,
                                 target_vertices: int):
    """pymeshlab's decimation of an envelope fast-simplification could not decimate
    cleanly (2-6 non-manifold edges or a pinched vertex left on GDBot, Gobot, the Wizard
    and Sophia), from the envelope sampled every :data:`COARSE_ENVELOPE_STEP` cells: a
    quarter of the triangles (23-31k instead of 93-127k), so 0.25-0.4 s instead of
    1.2-2.1 s, and the same skeletons (Gobot's, the Wizard's and Sophia's byte for byte;
    GDBot's limbs 2.77 -> 2.84 % of the height off). Where the coarse envelope is
    already near the target (a small or simple body), the fine one is decimated as before.

    What lost: fast-simplification on the coarse envelope (it passes its check there on
    three of the four, but GDBot's curve skeleton is then no human: 2.77 -> 4.54 %); every
    envelope sampled every 2 cells (mean limb error 2.28 -> 2.41 %, raylib_girl 3.08 ->
    5.10 %); fast-simplification at other scales and aggressiveness (1 of 18 settings
    passes, a different one per character); manifold3d's simplify (0.35-0.6 s, no target
    count)."""
    cv, cf = envelope_surface(env, COARSE_ENVELOPE_STEP)
    if len(cf) and len(cv) > 1.15 * target_vertices:
        cv, cf, how = _pymeshlab_decimate(cv, cf, target_vertices)
        if len(cf) and _closed_manifold(cf):
            return cv, cf, f"{how} (envelope sampled every {COARSE_ENVELOPE_STEP} cells)"
    return _pymeshlab_decimate(v, f, target_vertices)


@dataclass(frozen=True)
class ProxyBase:
    """What every proxy of one mesh starts from (:func:`proxy_base`), whatever its target
    size: the mesh cleaned in the unit-diagonal frame (``center``, ``scale``) and, when
    it is enveloped, the envelope (its field and its fine surface, as ``vertices`` /
    ``faces``). A second proxy of the same mesh (the skeleton's coarser retry) then
    decimates again without cleaning and voxelizing the mesh again."""

    mesh: Mesh
    envelope_arg: bool | None
    vertices: np.ndarray
    faces: np.ndarray
    center: np.ndarray
    scale: float
    env: EnvelopeField | None
    stats: dict

    @property
    def enveloped(self) -> bool:
        return self.env is not None


def proxy_base(mesh: Mesh, *, envelope: bool | None = None) -> ProxyBase:
    """Steps 1-2 of the module docstring for ``mesh`` (``envelope`` as in
    :func:`prepare_proxy`)."""
    stats: dict = {}
    t0 = time.perf_counter()
    lo, hi = mesh.bounding_box()
    center = (lo + hi) / 2.0
    scale = float(np.linalg.norm(hi - lo))
    if not scale > 0:
        raise InputFormatError(f"{mesh.source or 'mesh'}: all vertices coincide")
    v, f = clean_mesh((mesh.vertices - center) / scale, mesh.faces, 1e-7)
    if len(f) == 0:
        raise InputFormatError(f"{mesh.source or 'mesh'}: every face is degenerate")
    topo = topology(f)
    stats["input_topology"] = topo
    stats["clean_s"] = time.perf_counter() - t0
    closed = (
        topo["boundary_edges"] == 0
        and topo["non_manifold_edges"] == 0
        and topo["components"] == 1
        and topo["oriented"]
    )
    do_envelope = (not closed) if envelope is None else envelope
    env = None
    if do_envelope:
        t1 = time.perf_counter()
        env = envelope_field(v, f, ENVELOPE_CELL, ENVELOPE_OFFSET_CELLS)
        v, f = envelope_surface(env)
        if len(f) == 0:
            raise InputFormatError(f"{mesh.source or 'mesh'}: could not build a closed envelope")
        stats["envelope_s"] = time.perf_counter() - t1
        stats["envelope_vertices"] = len(v)
    stats["base_s"] = time.perf_counter() - t0
    return ProxyBase(mesh, envelope, v, f, center, scale, env, stats)


def prepare_proxy(mesh: Mesh, target_vertices: int = 5000, *, envelope: bool | None = None,
                  base: ProxyBase | None = None) -> Proxy:
    """Build the closed manifold working surface of ``mesh`` (see the module docstring).

    target_vertices: working resolution (default 5,000: enough for fingers-less limbs
    of a human to contract cleanly, small enough for sub-second contraction).
    envelope: force (True) or forbid (False) the volumetric envelope; None decides from
    the topology (open, non-manifold, badly oriented or several pieces -> envelope).
    base: :func:`proxy_base` of this ``mesh`` and ``envelope`` made before (another
    proxy of the same mesh), so that only the decimation runs; the same proxy results.
    """
    t0 = time.perf_counter()
    if base is None:
        base = proxy_base(mesh, envelope=envelope)
    elif base.mesh is not mesh or base.envelope_arg != envelope:
        raise ValueError("prepare_proxy: the base was made for another mesh or envelope choice")
    stats = dict(base.stats)  # total_s: this call's time (the base's when it made it)
    v, f, do_envelope = base.vertices, base.faces, base.enveloped
    t2 = time.perf_counter()
    pv, pf = v, f
    if len(pv) > 1.15 * target_vertices:
        if not do_envelope:
            pv, pf, stats["decimator"] = _decimate(pv, pf, target_vertices)
        else:  # a change of genus accepted: the envelope's tiny tunnels are artefacts
            pv, pf, stats["decimator"] = (
                _fast_decimate(pv, pf, target_vertices, keep_genus=False)
                or _decimate_envelope_carefully(base.env, pv, pf, target_vertices))
    stats["decimate_s"] = time.perf_counter() - t2
    if signed_volume(pv, pf) < 0:
        pf = pf[:, ::-1].copy()
    if not _closed_manifold(pf):
        raise InputFormatError(f"{mesh.source or 'mesh'}: could not build a closed manifold proxy")
    genus = max((2 - _euler(pv, pf)) // 2, 0)
    stats["proxy_vertices"] = len(pv)
    stats["proxy_faces"] = len(pf)
    stats["genus"] = int(genus)
    stats["total_s"] = time.perf_counter() - t0
    return Proxy(
        vertices=pv * base.scale + base.center,
        faces=pf,
        enveloped=bool(do_envelope),
        genus=int(genus),
        stats=stats,
        base=base,
    )
