"""Exceptions and warnings raised by helfrich."""

__all__ = ["MeshError", "MeshOrientationWarning", "HelfrichError"]


class HelfrichError(Exception):
    """Base class of every error helfrich raises on purpose."""


class MeshError(HelfrichError, ValueError):
    """A mesh cannot be used: the message names the problem, how many entities
    are affected, the first offending indices and how to fix it."""


class MeshOrientationWarning(UserWarning):
    """A closed mesh was oriented inwards (negative enclosed volume) and its faces
    were flipped so that normals point outwards."""
