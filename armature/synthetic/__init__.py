"""Generated test inputs with known ground truth (mannequin meshes with true joints)."""

from armature.synthetic.mannequin import (
    CANONICAL_JOINTS,
    END_POINTS,
    SEGMENTS,
    Mannequin,
    make_mannequin,
    transform,
)

__all__ = [
    "CANONICAL_JOINTS",
    "END_POINTS",
    "SEGMENTS",
    "Mannequin",
    "make_mannequin",
    "transform",
]
