"""Symmetric positive definite sparse solves, factored once and reused.

The state and adjoint problems of one geometry share a matrix, so one object factors
it once and solves many right-hand sides.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg.blas import daxpy, ddot, dnrm2, saxpy, sdot, snrm2
from threadpoolctl import ThreadpoolController

from .errors import SolverError

__all__ = ["SPDSolver", "Reordering", "numbering_locality", "first_appearance", "LOCAL_LINES_PER_ENTRY",
           "DIRECT_MAX_UNKNOWNS", "REUSED_DIRECT_MAX_UNKNOWNS", "REORDER_MIN_UNKNOWNS", "SINGLE_PRECISION_MIN_RTOL",
           "stiffness_solver_method"]

SINGLE_PRECISION_MIN_RTOL = 1e-9
"""CG solves to a tolerance this loose or looser (the analysis solves of
:func:`helfrich.mean_curvature`) iterate in single precision, with the residual recomputed in
double precision whenever the single-precision one has fallen by ``RELIABLE_UPDATE`` (reliable
updates, keeping the search direction): the stopping test is on the double-precision residual,
so the result meets ``rtol`` as before. On the 655k-vertex regularized lifting it takes the
same iterations as double precision (98 + 76 at 1e-8) in 0.7-1.05 s against 1.2-1.45 s. Tighter
solves (the energies' and gradients') stay in double precision: the rounding of the
single-precision steps is not a smooth function of the vertices, and central differences of
the energy would divide it by their step."""

RELIABLE_UPDATE = 0.01
"""Fall of the single-precision residual between two double-precision replacements (4-5 per
solve at 1e-8; 0.1 and 0.001 measured the same iterations)."""

REORDER_MIN_UNKNOWNS = 100_000
"""Smallest system whose CG solves may run on a renumbering of the unknowns
(:meth:`Reordering.for_cg`). Jacobi-CG is bound by the matrix-vector products' scattered reads
of x once the vectors no longer fit in cache: at 655k unknowns one regularized-lifting solve
took 6.5 s on a randomly renumbered mesh, 2.2-2.7 s in the icosphere's own numbering and 1.7 s
after RCM (0.41 s to compute, once per connectivity; benchmarks/RESULTS.md)."""

LOCAL_LINES_PER_ENTRY = 0.1
"""Largest :func:`numbering_locality` that CG solves run on as it is. Measured on the 2-core VM
at 655k unknowns, both regularized-lifting solves in single precision to 1e-8 against the same
after RCM: the generated meshes' own numbering (0.069) 0.80-0.84 s against 0.73-0.87 s, the same;
2 % of the vertices swapped at random (0.091) 0.89-1.00 against 0.79-0.86; 5 % (0.122) 0.95-1.03
against 0.73-0.87; 20 % (0.279) 1.30-1.35 against 0.94-0.97; all of them (0.749) 1.54-1.66
against 0.82-0.85. RCM with its renumbered matrix costs about 0.3 s, once per connectivity."""


def _row_entries(indptr: np.ndarray, rows: np.ndarray, dtype=np.int64) -> tuple[np.ndarray, np.ndarray]:
    """The CSR positions of the entries of ``rows`` (k,), row after row, each row's in its order:
    (indptr (k + 1,) int64 of the rows taken together, positions (nnz_k,) of ``dtype``)."""
    lengths = np.take(np.diff(indptr), rows)
    new_indptr = np.zeros(rows.size + 1, dtype=np.int64)
    np.cumsum(lengths, out=new_indptr[1:])
    offset = np.take(indptr[:-1], rows)
    offset -= new_indptr[:-1]
    src = np.repeat(offset.astype(dtype), lengths)  # each entry's row start, shifted ...
    del offset, lengths
    src += np.arange(src.size, dtype=dtype)  # ... by its place among the taken entries
    return new_indptr, src


def numbering_locality(indptr: np.ndarray, indices: np.ndarray, perm: np.ndarray | None = None) -> float:
    """How scattered a product by a matrix with this CSR pattern reads x: the distinct 64-byte
    lines of a single-precision x (16 entries each) that 2048 consecutive rows read, per entry,
    pooled over 32 such blocks spread evenly over the rows (deterministic, a few ms at 655k
    rows). For the P1 pattern at 655k vertices: 0.018 after RCM, 0.069 in a generated icosphere's
    own numbering, 0.75 in a random one.
    ``perm``: judge the numbering in which unknown ``perm[k]`` becomes k instead (new-to-old)."""
    n = indptr.size - 1
    block = min(2048, n)
    samples = 32
    rows = (np.linspace(0, n - block, samples).astype(np.int64)[:, None] + np.arange(block)).ravel()
    if perm is not None:
        inv = np.empty(n, dtype=np.int64)
        inv[perm] = np.arange(n)
        rows = np.take(perm, rows)
    row_ptr, src = _row_entries(indptr, rows)
    cols = np.take(indices, src).astype(np.int64)
    if perm is not None:
        cols = np.take(inv, cols)
    key = np.repeat(np.arange(samples, dtype=np.int64), np.diff(row_ptr[::block])) << 40
    key |= cols >> 4
    key.sort()
    return float((np.count_nonzero(np.diff(key)) + 1) / key.size)


DIRECT_MAX_UNKNOWNS = 250_000
"""Largest stiffness-dominated system factored directly for a few solves (the fairing of a
remeshing step). On the H1 metric one-off solves are already cheaper with multigrid at 164k
vertices (setup and one solve 3.7 s against 12.8 s, benchmarks/metric_solve.py); the limit
stays where it was because the fairing's own matrix has not been measured."""

REUSED_DIRECT_MAX_UNKNOWNS = 700_000
"""Largest stiffness-dominated system factored directly when the factor serves tens of solves
(the relaxation's H1 metric: 9-15 components per iteration for 10-40 iterations). Measured at
655k vertices (COLAMD, benchmarks/metric_solve.py): factor 140 s and 200M nonzeros (2.4 GB),
then 0.64 s per solved component, against 2.5 s of multigrid setup and 3.3 s per component:
about 520 s (15 components per iteration) against 1580 s (12) over one refactorization period
of 40 iterations. Above, the factor's fill (~n^1.2) outgrows a laptop's memory before its
time (~n^1.8) stops paying."""

_CONTROLLER = None


def _one_blas_thread():
    """Context limiting BLAS to one thread: the dot products inside CG are small and
    OpenBLAS's threading makes them many times slower on busy 2-core machines
    (measured: see benchmarks/RESULTS.md)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


def stiffness_solver_method(n: int, reused: bool = False) -> str:
    """"direct" up to :data:`DIRECT_MAX_UNKNOWNS` unknowns (:data:`REUSED_DIRECT_MAX_UNKNOWNS`
    if the factor is ``reused`` for many solves), "amg" above: for K-dominated matrices, on
    which Jacobi-CG needs thousands of iterations (3695 for one H1-metric solve at 655k
    vertices) and smoothed-aggregation AMG a few tens (benchmarks/RESULTS.md)."""
    return "direct" if n <= (REUSED_DIRECT_MAX_UNKNOWNS if reused else DIRECT_MAX_UNKNOWNS) else "amg"


def first_appearance(faces: np.ndarray, n: int) -> np.ndarray:
    """The vertices (n,) in the order in which the rows of ``faces`` (m, 3) first name them
    (new-to-old; every vertex must occur)."""
    from .mesh import stable_argsort

    corner, vertex = stable_argsort(faces.reshape(-1).astype(np.int64), n - 1, overwrite=True)
    first = corner[np.flatnonzero(np.r_[True, vertex[1:] != vertex[:-1]])]  # per vertex, ascending
    if first.size != n:
        raise ValueError(f"the faces name {first.size} of the {n} vertices")
    # the vertices by ascending first corner: first corners are distinct, so mark them instead of
    # sorting them
    marked = np.zeros(vertex.size, dtype=bool)
    marked[first] = True
    at = np.empty(vertex.size, dtype=np.int64)
    at[first] = np.arange(n)
    return at[marked]


class Reordering:
    """A symmetric renumbering of the unknowns of one CSR sparsity pattern, set up once and
    applied to every matrix with that pattern and to the vectors of its solves.

    Parameters
    ----------
    indptr, indices : (n + 1,), (nnz,) int arrays
        The pattern (column indices ascending within each row, as the P1 matrices have them).
    perm : (n,) int array
        New-to-old numbering: unknown ``perm[k]`` becomes unknown k.

    Attributes
    ----------
    map : (nnz,) int32 (int64 above 2^31 entries)
        ``A_new.data = A.data[map]`` for any matrix ``A`` with the pattern.
    indptr, indices
        The renumbered pattern: row k holds old row ``perm[k]``'s entries in their order there,
        columns renumbered (so not ascending: CSR products do not need them sorted).
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, perm: np.ndarray):
        n = indptr.size - 1
        self.n = n
        self.perm = np.asarray(perm, dtype=np.int64)
        # 32-bit positions where they fit: half the memory to fault in and to move (4.6M entries)
        idx = np.int32 if indices.size < 2**31 else np.int64
        inv = np.empty(n, dtype=idx)
        inv[self.perm] = np.arange(n, dtype=idx)
        # new row k is old row perm[k], moved whole: its entries keep their order within the row
        # (a matrix-vector product does not need ascending columns; sorting them cost 0.08-0.15 s
        # at 4.6M entries, more than building the rest)
        self.indptr, src = _row_entries(indptr, self.perm, idx)  # src: old position of each new entry
        cols = np.take(indices, src)
        self.indices = np.take(inv, cols, out=cols) if cols.dtype == idx else np.take(inv, cols).astype(np.int32)
        self.map = src
        self._source = (indptr, indices)

    @classmethod
    def for_cg(cls, indptr: np.ndarray, indices: np.ndarray, faces: np.ndarray) -> Reordering | None:
        """The numbering the CG solves of a P1 pattern run on: None (the mesh's own) if its
        :func:`numbering_locality` is at most :data:`LOCAL_LINES_PER_ENTRY`; else the vertices in
        the order in which ``faces`` (m, 3) first name them, if that one is local (a mesh whose
        vertices were numbered at random, as by hashing, with its faces in order); else reverse
        Cuthill-McKee. The first costs a few ms, the second 0.07 s, RCM 0.1-0.2 s at 655k
        vertices; each renumbering costs 0.04 s more to set up."""
        if numbering_locality(indptr, indices) <= LOCAL_LINES_PER_ENTRY:
            return None
        perm = first_appearance(faces, indptr.size - 1)
        if numbering_locality(indptr, indices, perm) <= LOCAL_LINES_PER_ENTRY:
            return cls(indptr, indices, perm)
        return cls.reverse_cuthill_mckee(indptr, indices)

    @classmethod
    def reverse_cuthill_mckee(cls, indptr: np.ndarray, indices: np.ndarray) -> Reordering:
        """The bandwidth-reducing RCM renumbering of a symmetric pattern (scipy.sparse.csgraph)."""
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        n = indptr.size - 1
        graph = sp.csr_matrix((np.ones(indices.size, dtype=np.int8), indices, indptr), shape=(n, n))
        return cls(indptr, indices, reverse_cuthill_mckee(graph, symmetric_mode=True))

    def matrix(self, A: sp.csr_matrix) -> sp.csr_matrix:
        """``P A P^T`` for ``A`` (n, n) with this pattern: one gather of its values."""
        indptr, indices = self._source
        if A.shape != (self.n, self.n) or A.nnz != indices.size or not (
                (A.indices is indices or np.array_equal(A.indices, indices)) and np.array_equal(A.indptr, indptr)):
            raise ValueError("the matrix does not have the sparsity pattern this reordering was made for")
        return sp.csr_matrix((np.take(A.data, self.map), self.indices, self.indptr), shape=A.shape)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """(n,) in the old numbering -> the new one."""
        return np.take(x, self.perm)

    def backward(self, y: np.ndarray) -> np.ndarray:
        """(n,) in the new numbering -> the old one."""
        out = np.empty_like(y)
        out[self.perm] = y
        return out


class SPDSolver:
    """Solve ``A x = b`` for a sparse SPD matrix ``A`` (n, n).

    Parameters
    ----------
    A : sparse matrix
    method : {"auto", "direct", "cg", "amg"}
        "cg": Jacobi-preconditioned conjugate gradients to ``rtol`` (the default
        for "auto": the mass and regularized-lifting matrices are well conditioned,
        tens of iterations at any size). "direct": sparse LU, exact to round-off but 10-20x
        slower than CG on those matrices beyond 10^4 unknowns (the relaxation's stiffness-
        dominated H1 metric is the opposite case). "amg": CG preconditioned by a
        smoothed-aggregation multigrid V-cycle (pyamg), set up once, for large
        stiffness-dominated matrices.
    ordering : str
        SuperLU column ordering of the direct method ("MMD_ATA" by default; the H1 metric of
        the relaxation uses "COLAMD", faster on that matrix).
    rtol : float
        Relative residual of the CG solves.
    reordering : Reordering, optional
        Run the CG solves on this renumbering of the unknowns (same results to rounding; the
        estimators pass :attr:`helfrich.mesh.Topology.cg_reordering` for large meshes).

    Attributes
    ----------
    A : csr_matrix or None
        The matrix; None with a ``reordering``, whose renumbered copy is the one kept.
    iterations : list of int
        CG (or multigrid-CG) iterations of every solve so far.
    """

    def __init__(self, A, method: str = "auto", rtol: float = 1e-10, ordering: str = "MMD_ATA",
                 reordering: Reordering | None = None):
        self.A = sp.csr_matrix(A)
        self.reordering = None
        if method == "auto":
            method = "cg"
        if method not in ("direct", "cg", "amg"):
            raise ValueError(f"unknown solver method {method!r}; use 'auto', 'direct', 'cg' or 'amg'")
        self.method = method
        self.rtol = rtol
        self.iterations: list[int] = []
        self._single_cache = None
        if method == "direct":
            # MMD on A^T A: factors as fast as COLAMD and solves ~10x faster on these matrices
            try:
                self._lu = spla.splu(self.A.tocsc(), permc_spec=ordering)
            except RuntimeError as exc:  # SuperLU: "Factor is exactly singular"
                raise SolverError(f"sparse factorization failed ({exc}): the geometry is degenerate") from None
        elif method == "amg":
            import pyamg  # half a second to import, and needed only on large meshes

            self._ml = pyamg.smoothed_aggregation_solver(self.A, symmetry="hermitian")
        elif reordering is not None:
            self.reordering = reordering
            self._A_cg = reordering.matrix(self.A)
            self._dinv = 1.0 / self._A_cg.diagonal()
            self.A = None  # only the renumbered copy is used: one matrix held, not two
        else:
            self._A_cg = self.A
            self._dinv = 1.0 / self.A.diagonal()

    @property
    def achieved_rtol(self) -> float:
        """The relative residual every solve meets: ``rtol``, or 0 for the direct method."""
        return 0.0 if self.method == "direct" else self.rtol

    def with_rtol(self, rtol: float) -> SPDSolver:
        """This solver iterating to ``rtol`` instead: a copy sharing the matrix, its renumbering,
        preconditioner or factorization (nothing is set up again); its own iteration log."""
        if self._single_cache is None and self.method == "cg" and rtol >= SINGLE_PRECISION_MIN_RTOL:
            self._single()  # made here so that both share it
        other = copy.copy(self)
        other.rtol = rtol
        other.iterations = []
        return other

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None, *, smooth: bool = True) -> np.ndarray:
        """x (n,) or (n, k) with ``A x = b`` to relative residual ``rtol``, from ``x0`` if given.

        ``smooth=False`` lets CG iterate in single precision (reliable updates) at any
        tolerance: the result meets ``rtol`` all the same, but its rounding is not a smooth
        function of A and b. For solutions that are never differenced (the adjoints of a
        gradient); CG solves to :data:`SINGLE_PRECISION_MIN_RTOL` or looser do so anyway."""
        b = np.asarray(b, dtype=np.float64)
        if self.method == "direct":
            return self._lu.solve(b)
        if self.method == "amg":
            return self._amg(b, x0)
        if b.ndim == 2:
            return np.stack([self.solve(b[:, k], smooth=smooth) for k in range(b.shape[1])], axis=1)
        R = self.reordering
        if R is not None:
            b, x0 = R.forward(b), None if x0 is None else R.forward(x0)
        with _one_blas_thread():
            if self.rtol >= SINGLE_PRECISION_MIN_RTOL or not smooth:
                x = _pcg_mixed(self._A_cg, self._single(), b, self.rtol, x0, self.iterations)
            else:
                x = _pcg(self._A_cg, b, self._dinv, self.rtol, x0, self.iterations)
        return x if R is None else R.backward(x)

    def _single(self):
        """(A32, dinv32, c): ``c A`` in single precision, scaled so its diagonal's largest entry is
        1 (meshes in any unit neither overflow nor underflow), its inverse diagonal, and c.
        Made on first use and shared by the copies of :meth:`with_rtol`."""
        if self._single_cache is None:
            c = float(self._dinv.min())  # 1 / max diag
            A = self._A_cg
            A32 = sp.csr_matrix(((A.data * c).astype(np.float32), A.indices, A.indptr), shape=A.shape)
            self._single_cache = (A32, (self._dinv / c).astype(np.float32), c)
        return self._single_cache


    def _amg(self, b, x0, maxiter=500):
        if b.ndim == 2:
            return np.stack([self._amg(b[:, k], None if x0 is None else x0[:, k]) for k in range(b.shape[1])], axis=1)
        bnorm = np.linalg.norm(b)
        if bnorm == 0.0:
            return np.zeros_like(b)
        res: list = []
        with _one_blas_thread():
            x = self._ml.solve(b, x0=x0, tol=self.rtol, maxiter=maxiter, accel="cg", residuals=res)
        if not (np.all(np.isfinite(x)) and res and res[-1] <= self.rtol * bnorm * (1 + 1e-6)):
            raise SolverError(f"multigrid-preconditioned CG did not reach rtol={self.rtol} in {maxiter} iterations "
                              f"(relative residual {res[-1] / bnorm if res else float('nan'):.1e})")
        self.iterations.append(len(res) - 1)
        return x


def _pcg(A, b, dinv, rtol, x0, log, maxiter=5000):
    """Plain Jacobi-PCG; SciPy's cg adds per-call overhead that dominates at these sizes.

    The vector updates are BLAS daxpy in place, without NumPy's temporaries: at 655k unknowns
    each iteration moves ~20 vectors of 5 MB through memory, and this took 1.21-1.25 s against
    1.41-1.48 s for the NumPy expressions on the regularized lifting's 126 iterations (the
    iterates agree to 1e-15)."""
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=np.float64)  # contiguous copies: updated in place
    r = b - A @ x if x0 is not None else np.array(b)
    bnorm = dnrm2(b)
    if bnorm == 0.0:
        return np.zeros_like(b)
    if dnrm2(r) <= rtol * bnorm:  # an exact warm start (a regular tetrahedron's uniform H): p would be 0
        log.append(0)
        return x
    z = dinv * r
    p = z.copy()
    rz = ddot(r, z)
    for it in range(1, maxiter + 1):
        Ap = A @ p
        a = rz / ddot(p, Ap)
        x = daxpy(p, x, a=a)  # x += a p (in place: x is contiguous)
        r = daxpy(Ap, r, a=-a)
        if dnrm2(r) <= rtol * bnorm:
            log.append(it)
            return x
        rz = _next_direction(dinv, r, z, p, rz, ddot)
    raise SolverError(f"conjugate gradients did not reach rtol={rtol} in {maxiter} iterations")


def _next_direction(dinv, r, z, p, rz: float, dot) -> float:
    """The Jacobi-preconditioned CG direction update, in place: z = D^-1 r, then
    p = z + (r.z / rz) p. Returns the new r.z (``dot``: the BLAS dot of the iteration's precision)."""
    np.multiply(dinv, r, out=z)
    rz_new = dot(r, z)
    p *= rz_new / rz
    p += z
    return rz_new


def _pcg_mixed(A, single, b, rtol, x0, log, maxiter=5000):
    """Jacobi-PCG in single precision with reliable updates (see :data:`SINGLE_PRECISION_MIN_RTOL`).

    The single-precision iteration solves for the correction y of the double-precision x, on
    ``c A`` with the start's residual scaled to unit norm (any mesh unit stays inside single
    precision's range). Whenever its residual has fallen by :data:`RELIABLE_UPDATE`, x takes
    the correction and the residual is recomputed from x in double precision; the search
    direction carries on (restarting CG there instead, plain iterative refinement, measured
    5-8 % more iterations), and the solve stops on the double-precision residual."""
    A32, dinv32, c = single
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=np.float64)  # contiguous: updated in place
    bnorm = dnrm2(b)
    if bnorm == 0.0:
        return np.zeros_like(b)
    r64 = b - A @ x if x0 is not None else np.array(b)
    scale = dnrm2(r64)
    if scale <= rtol * bnorm:  # an exact warm start
        log.append(0)
        return x
    goal = rtol * bnorm / scale  # the stopping test in the scaled units
    r = (r64 / scale).astype(np.float32)
    y = np.zeros_like(r)
    z = dinv32 * r
    p = z.copy()
    rz = sdot(r, z)
    replace_at = RELIABLE_UPDATE
    for it in range(1, maxiter + 1):
        Ap = A32 @ p
        a = rz / sdot(p, Ap)
        y = saxpy(p, y, a=a)
        r = saxpy(Ap, r, a=-a)
        rn = snrm2(r)
        if not math.isfinite(rn):
            break
        if rn <= replace_at or rn <= goal:
            # (c A) y = r / scale: x += c scale y, then the true residual replaces the recursive one
            x = daxpy(y.astype(np.float64), x, a=c * scale)
            r64 = b - A @ x
            rn64 = dnrm2(r64)
            if rn64 <= rtol * bnorm:
                log.append(it)
                return x
            r = (r64 / scale).astype(np.float32)
            y[:] = 0.0
            replace_at = RELIABLE_UPDATE * rn64 / scale
        rz = _next_direction(dinv32, r, z, p, rz, sdot)
    raise SolverError(f"conjugate gradients did not reach rtol={rtol} in {maxiter} iterations")
