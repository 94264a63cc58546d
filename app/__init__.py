"""Armature app package."""
