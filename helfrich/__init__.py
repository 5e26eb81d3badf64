"""helfrich: Canham-Helfrich-Evans bending energy of closed triangle meshes.

Conventions: vertices (n, 3) float64, faces (m, 3) int64 counter-clockwise seen from
outside; H = (k1 + k2)/2 > 0 on an outward sphere (H = 1/R); W = 2 kappa_b int (H - H0)^2;
e = W / (8 pi kappa_b); reduced volume v = 6 sqrt(pi) V / A^(3/2).
"""

import logging

from ._version import __version__
from .allocator import adapt_malloc_thresholds_unless_disabled, keep_freed_memory
from .curvature import METHODS, curvature_state, mean_curvature
from .energy import EnergyTerms, bending_energy, energy
from .estimators import ESTIMATORS, Estimator, get_estimator
from .errors import HelfrichError, MeshError, MeshOrientationWarning, UnresolvedPatchWarning
from .fitting import FittedCurvature, fit_curvature
from .generators import (
    ellipsoid,
    icosphere,
    irregular_ellipsoid,
    irregular_icosphere,
    irregular_torus,
    torus,
)
from .gradient import EnergyGradient, area_gradient, energy_and_gradient, shape_gradient, volume_gradient
from .io import read, write
from .mesh import Mesh
from .optimize import Relaxation, RelaxResult, relax, relax_coarse_to_fine
from .options import RelaxOptions
from .spectrum import StabilityResult, stability
from .viz import RenderError, snapshot

# glibc's malloc: the thresholds it would reach after the first large array is freed, now
# (helfrich.allocator: no page faults per call on the gradient's temporaries below 60 MiB)
adapt_malloc_thresholds_unless_disabled()

# a library logs, the application decides where it goes (the command line: stdout, -v/-q)
logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "Mesh", "MeshError", "MeshOrientationWarning", "HelfrichError",
    "read", "write",
    "icosphere", "ellipsoid", "torus", "irregular_icosphere", "irregular_ellipsoid", "irregular_torus",
    "mean_curvature", "curvature_state", "fit_curvature", "FittedCurvature", "UnresolvedPatchWarning", "METHODS", "ESTIMATORS", "Estimator", "get_estimator",
    "bending_energy", "energy", "EnergyTerms",
    "energy_and_gradient", "shape_gradient", "area_gradient", "volume_gradient", "EnergyGradient",
    "relax", "relax_coarse_to_fine", "RelaxOptions", "stability", "StabilityResult", "Relaxation", "RelaxResult", "snapshot", "RenderError",
    "keep_freed_memory", "__version__",
]
