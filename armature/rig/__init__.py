"""Skin weights (bone heat) and rigged / animated glTF 2.0 binary export."""

from armature.rig.weights import skin_weights

__all__ = ["skin_weights"]
