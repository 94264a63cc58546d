"""Meshes: loading (OBJ, PLY, OFF, glTF/GLB by our readers, STL by trimesh, FBX by ufbx;
:mod:`armature.mesh.io` says why), validation, proxy preparation.

pymeshlab (the decimation fallback) is imported only inside the function that needs it.
"""

from armature.mesh.io import FORMATS, load_mesh, select_part
from armature.mesh.model import Mesh, SourceFrame
from armature.mesh.proxy import Proxy, prepare_proxy
from armature.mesh.validate import MAX_FACES, MAX_VERTICES, validate_arrays


def mesh_from_arrays(vertices, faces, *, source: str = "", **limits) -> Mesh:
    """A validated :class:`Mesh` from in-memory arrays (same checks as :func:`load_mesh`)."""
    v, f = validate_arrays(vertices, faces, source or "mesh", **limits)
    return Mesh(vertices=v, faces=f, source=source)


__all__ = [
    "FORMATS",
    "MAX_FACES",
    "MAX_VERTICES",
    "Mesh",
    "Proxy",
    "SourceFrame",
    "load_mesh",
    "mesh_from_arrays",
    "prepare_proxy",
    "select_part",
    "validate_arrays",
]
