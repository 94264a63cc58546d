"""Laplacian mesh contraction (Au et al. 2008) with a reusable sparse factorisation."""

from armature.contraction.iterate import ContractionResult, contract
from armature.contraction.laplacian import cotangent_laplacian, robust_laplacian, vertex_areas

__all__ = ["ContractionResult", "contract", "cotangent_laplacian", "robust_laplacian", "vertex_areas"]
