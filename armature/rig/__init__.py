"""Skin weights (geodesic voxel binding) and rigged / animated glTF 2.0 binary export.

- :func:`skin_weights` — (V, 4) joint indices and weights for a mesh and a skeleton;
- :func:`export_glb` / :func:`build_glb` — the skinned (animated) mesh as GLB file / bytes;
- :func:`rig_file` / :func:`rig_arrays` — mesh → skeleton → weights → fitted motion, as a
  :class:`RiggedMesh` with ``glb_bytes()`` and ``write_glb(path)``;
- :func:`pose_vertices` — linear blend skinning, for checks and previews.
"""

from armature.rig.gltf import build_glb, export_glb
from armature.rig.pipeline import RiggedMesh, fit_motion, load_motion, rig_arrays, rig_file
from armature.rig.skinning import pose_vertices
from armature.rig.weights import skin_weights

__all__ = ["skin_weights", "export_glb", "build_glb", "rig_file", "rig_arrays", "RiggedMesh",
           "fit_motion", "load_motion", "pose_vertices"]
