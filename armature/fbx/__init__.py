"""FBX input: characters (meshes in their bind pose) and takes (as BVH motions).

The file is read by ufbx in a child process (:mod:`armature.fbx._extract` says why);
:func:`read_fbx` gives plain arrays, :func:`read_fbx_motion` a BVH Motion. Meshes are
loaded through :func:`armature.mesh.load_mesh` like every other format.
"""

from armature.fbx.motion import read_fbx_motion
from armature.fbx.scene import FbxMesh, FbxScene, FbxSettings, read_fbx

__all__ = ["FbxMesh", "FbxScene", "FbxSettings", "read_fbx", "read_fbx_motion"]
