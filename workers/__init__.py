"""Armature workers package."""
