"""Exceptions and warnings raised by helfrich."""

__all__ = ["MeshError", "MeshOrientationWarning", "HelfrichError", "CheckpointError", "SolverError",
           "UnresolvedPatchWarning"]


class HelfrichError(Exception):
    """Base class of every error helfrich raises on purpose."""


class MeshError(HelfrichError, ValueError):
    """A mesh cannot be used: the message names the problem, how many entities
    are affected, the first offending indices and how to fix it."""


class CheckpointError(HelfrichError, ValueError):
    """A checkpoint cannot be resumed: unreadable, incomplete, or written for another mesh or
    other parameters. The message says which and what to do."""


class SolverError(HelfrichError, RuntimeError):
    """A sparse linear solve failed: conjugate gradients did not converge, or a factor is
    exactly singular (a degenerate geometry)."""


class MeshOrientationWarning(UserWarning):
    """A closed mesh was oriented inwards (negative enclosed volume) and its faces
    were flipped so that normals point outwards."""


class UnresolvedPatchWarning(UserWarning):
    """Some vertices' fitting patches are not height functions over their tangent planes
    (a neighbour lies more than 45 degrees off the plane): the mesh is too coarse there for
    :func:`helfrich.fit_curvature`, and those vertices' values are unreliable."""
