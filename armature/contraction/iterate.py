"""Laplacian mesh contraction (Au et al. 2008; seed paper §IV-A).

Each iteration solves, in the least-squares sense,

    [ W_L L ]         [    0    ]
    [  W_H  ]  V'  =  [ W_H V   ]        i.e.  (W_L² LᵀL + W_H²) V' = W_H² V,

with L the cotangent Laplacian of the current (contracting) mesh, then updates
``W_L ← s_L W_L`` and ``W_H,i ← W_H,i⁰ √(A_i⁰ / A_i)`` (A_i the one-ring area).

Scale: the mesh is first centred and scaled to unit total area, so the same weights
work for a mesh in millimetres or in metres (L is dimensionless).

Defaults and why (measured on 5k-vertex proxies of the shared humans, the synthetic
mannequin and Fertility, on 2 shared, loaded cores):

* ``laplacian="robust"``: the intrinsic-Delaunay Laplacian of ``robust-laplacian``.
  The extrinsic cotangent Laplacian on the mesh's own connectivity (its pattern never
  changes, which would allow a numeric-only refactorisation) diverged on every human at
  the 3rd-4th iteration, with any clamping of the cotangents tried ([1e-4, 1e3],
  [-1e3, 1e3], [0, 100], [1e-3, 10]): the area ratio went 0.31, 0.12, then back up
  to 0.4-0.9, because needle triangles of a contracting mesh make the extrinsic
  operator meaningless. The intrinsic operator does not care and contracts
  monotonically; it is kept as ``laplacian="cotangent"`` for comparison.
* ``wl0 = 0.25·√F`` (F faces) at unit total area: skeletor's 1/(10√Ā) is 0.1·√F in
  that normalisation; 0.25 contracts limbs in fewer iterations. Nodes' mean distance
  to the mannequin's true axes was 0.46 % of the height with 0.1, 0.61 % with 0.25,
  1.0 % with 1.0 (on the contracted vertices; refined nodes are ~0.45 % with 0.25).
* ``wh0 = 1``, ``sl = 2`` (the seed's and Au's values).
* stop after ``max_iterations=8`` (the area ratio is then 3-8e-3 and the skeleton the
  same as after 10 or 15: leaf counts, leaf significance and axis distance unchanged on
  the humans and mannequins; 5-6 iterations were not always enough for CesiumMan's head), below ``area_ratio=1e-3``, when an iteration
  shrinks the area by less than 2 % once W_L has stopped growing, or on divergence
  (non-finite positions, the area growing by 10 %, or the mesh expanding), in which
  case the last good iterate is kept.
* ``solver="qdldl"``: LDLᵀ with AMD ordering. The intrinsic Laplacian's pattern changes
  with its edge flips, so each iteration is usually a fresh factorisation; when the
  pattern is unchanged (identical ``indptr``/``indices``) only the numeric
  refactorisation (``update``) runs. CPU time on the 5k MakeHuman proxy, 3 right-hand
  sides (``bench/curve_skeleton.py --solvers``, best of 5): qdldl 15 ms fresh, 7.8 ms
  refactorised with the same pattern; SuperLU 52 ms; Jacobi-PCG warm-started ~900 ms
  (the system gets ill-conditioned as W_L grows). Building the robust Laplacian costs
  20 ms, the cotangent one 6.7 ms. ``bench/curve_skeleton.py --solvers``
  re-measures this.

Speed, measured (5k proxies, 2 shared cores): one iteration is ~20 ms of robust
Laplacian (the C++ call itself; the proxy is not intrinsically Delaunay, 15-33 % of its
edges have negative cotangent weights from the first iteration, so the flips cannot be
skipped), ~12 ms of factorisation, ~5 ms of assembly. Tried and rejected:

* factorising on the union of the patterns seen so far (explicit zeros, numeric
  ``update`` when the new pattern fits): every iteration's flips add entries, so it
  never fitted, and the growing union's fill made contraction ~1.7x slower;
* the quasi-definite augmented system ``[-I, W_L L; W_L L, W_H²]`` (no L² fill): as fast
  as the normal equations with qdldl, and 10⁴x less accurate at the last W_L;
* fewer iterations or a coarser proxy (``score_skeleton.py`` mean limb error on the
  three shared humans, baseline 1.66 %): 7 iterations 1.69 %, 6: 1.77 %, s_L = 3 with 6:
  1.74 %, rebuilding L only every other iteration: 1.77-2.06 %, 4,000 proxy vertices:
  1.72 %, 3,500: 1.79 % (CesiumMan is the most sensitive);
* neither the Laplacian bindings nor qdldl release the GIL, so a second thread gains
  nothing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from armature.contraction.laplacian import cotangent_laplacian, robust_laplacian, vertex_areas


@dataclass
class ContractionResult:
    """Contracted vertex positions (input units, same order as the input) and history.

    history: one dict per accepted iteration (area_ratio, volume_ratio, wl, seconds).
    stop_reason: "area_ratio", "max_iterations", "diverged" or "stalled".
    """

    vertices: np.ndarray
    iterations: int
    stop_reason: str
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    refactorizations: int = 0
    factorizations: int = 0


class _SPDSolver:
    """Solves A X = B for a sequence of SPD matrices, reusing the symbolic analysis if it can."""

    def __init__(self, kind: str):
        if kind not in ("qdldl", "superlu", "pcg"):
            raise ValueError(f"unknown solver {kind!r}")
        self.kind = kind
        self._qd = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self.refactorizations = 0
        self.factorizations = 0

    def solve(self, A: sp.csc_matrix, B: np.ndarray, x0: np.ndarray, *,
              upper: bool = False) -> np.ndarray:
        """A (CSC, sorted indices): the full matrix, or with ``upper=True`` its upper
        triangle only (enough for qdldl; the other solvers need the full matrix)."""
        if upper and self.kind != "qdldl":
            A = (A + sp.triu(A, k=1, format="csc").T).tocsc()
        if self.kind == "qdldl":
            import qdldl

            U = A if upper else sp.triu(A, format="csc")
            U.sort_indices()
            same = (
                self._pattern is not None
                and np.array_equal(self._pattern[0], U.indptr)
                and np.array_equal(self._pattern[1], U.indices)
            )
            if same:
                self._qd.update(U, upper=True)
                self.refactorizations += 1
            else:
                self._qd = qdldl.Solver(U, upper=True)
                self._pattern = (U.indptr.copy(), U.indices.copy())
                self.factorizations += 1
            return np.column_stack([self._qd.solve(np.ascontiguousarray(B[:, k])) for k in range(3)])
        if self.kind == "superlu":
            from scipy.sparse.linalg import splu

            lu = splu(A.tocsc())
            self.factorizations += 1
            return lu.solve(np.ascontiguousarray(B))
        from scipy.sparse.linalg import LinearOperator, cg

        d = A.diagonal()
        M = LinearOperator(A.shape, matvec=lambda x: x / d, dtype=np.float64)
        out = np.empty_like(B)
        for k in range(3):
            out[:, k], _ = cg(A, B[:, k], x0=x0[:, k], M=M, rtol=1e-9, maxiter=2000)
        self.factorizations += 1
        return out


def _upper(M: sp.spmatrix) -> sp.csc_matrix:
    """Upper triangle (diagonal included) of a square sparse matrix, CSC with sorted indices.

    Masks the CSC arrays directly (scipy's ``triu`` goes through COO: ~2 ms of each
    iteration at 5k vertices).
    """
    M = M.tocsc()
    M.sort_indices()
    n = M.shape[0]
    col = np.repeat(np.arange(n), np.diff(M.indptr))
    keep = M.indices <= col
    indptr = np.concatenate([[0], np.cumsum(np.bincount(col[keep], minlength=n))])
    return sp.csc_matrix((M.data[keep], M.indices[keep], indptr), shape=M.shape)


def contract(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    wl0: float | None = None,
    wh0: float = 1.0,
    sl: float = 2.0,
    area_ratio: float = 1e-3,
    max_iterations: int = 8,
    max_wl_factor: float = 2048.0,
    divergence_growth: float = 1.1,
    laplacian: str = "robust",
    solver: str = "qdldl",
    progress: Callable[[int, float], None] | None = None,
) -> ContractionResult:
    """Contract a closed triangle mesh towards its curve skeleton.

    vertices (V, 3) any units, faces (F, 3). Returns positions in the same units and
    frame. wl0: initial Laplacian weight (None: 0.25·√F, see the module docstring);
    wh0: initial attraction weight; sl: W_L growth per iteration; area_ratio: stop when
    the surface area falls below this fraction of the original; max_wl_factor: W_L stops
    growing at wl0·max_wl_factor; laplacian: "robust" (default) or "cotangent" (fixed
    pattern, unstable past a few iterations); solver: "qdldl" (default), "superlu" or "pcg". progress(iteration,
    fraction done: of the iteration cap or of the log-area target, whichever is further)
    is called after each iteration.
    """
    t0 = time.perf_counter()
    v_in = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    center = v_in.mean(axis=0)
    a0_total = float(vertex_areas(v_in, faces).sum() / 3.0)
    if not a0_total > 0:
        raise ValueError("cannot contract a mesh of zero area")
    scale = math.sqrt(a0_total)
    V = (v_in - center) / scale  # unit total area

    lap = cotangent_laplacian if laplacian == "cotangent" else robust_laplacian
    if laplacian not in ("cotangent", "robust"):
        raise ValueError(f"unknown laplacian {laplacian!r}")
    wl = 0.25 * math.sqrt(len(faces)) if wl0 is None else float(wl0)
    wl_max = wl * max_wl_factor
    A0 = np.maximum(vertex_areas(V, faces), 1e-300)
    WH = np.full(len(V), float(wh0))
    area_prev = 1.0
    diag0 = float(np.linalg.norm(V.max(0) - V.min(0)))
    solver_ = _SPDSolver(solver)
    history: list[dict] = []
    stop = "max_iterations"
    it = 0
    target_log = -math.log(area_ratio)
    for it in range(1, max_iterations + 1):
        ti = time.perf_counter()
        L = lap(V, faces).tocsc()  # symmetric: LᵀL = L L (no transpose copy)
        U = _upper(L @ L)
        U.data *= wl * wl
        U.data[U.indptr[1:] - 1] += WH * WH  # the diagonal closes each column of U
        B = (WH * WH)[:, None] * V
        Vn = solver_.solve(U, B, V, upper=True)
        areas = vertex_areas(Vn, faces)
        area = float(areas.sum() / 3.0)
        diag = float(np.linalg.norm(Vn.max(0) - Vn.min(0))) if np.isfinite(Vn).all() else math.inf
        if not np.isfinite(Vn).all() or area > divergence_growth * area_prev or diag > 1.5 * diag0:
            stop = "diverged"
            it -= 1
            break
        stalled = area > 0.98 * area_prev and wl >= wl_max
        V = Vn
        history.append(
            {
                "iteration": it,
                "area_ratio": area,
                "wl": wl,
                "seconds": time.perf_counter() - ti,
            }
        )
        if progress is not None:
            done = max(it / max_iterations, -math.log(max(area, 1e-300)) / target_log)
            progress(it, min(1.0, done))
        if area < area_ratio:
            stop = "area_ratio"
            break
        if stalled:
            stop = "stalled"
            break
        area_prev = area
        wl = min(wl * sl, wl_max)
        WH = wh0 * np.sqrt(A0 / np.maximum(areas, 1e-12 * A0))
    return ContractionResult(
        vertices=V * scale + center,
        iterations=it,
        stop_reason=stop,
        history=history,
        seconds=time.perf_counter() - t0,
        refactorizations=solver_.refactorizations,
        factorizations=solver_.factorizations,
    )
