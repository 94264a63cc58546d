"""Armature core library: pure functions on numpy arrays.

Mesh -> curve skeleton -> 17-joint animation skeleton; Kinect recordings -> BVH motion;
retargeting. Nothing in this package imports the shells (``app``, ``workers``) or any
web, queue or database library.
"""

__version__ = "0.1.0"
