"""The lowest eigenpairs of a large rotor model: sparse shift-invert Arnoldi on its first-order pencil.

With x = [q, q'] the equation of motion M q'' + C q' + K q = 0 (C = D + Omega G0) is the pencil

    A x = lambda B x,   A = [[0, I], [-K, -C]],   B = [[I, 0], [0, M]]

(the dense :meth:`hil.rotor.RotorModel.modes` solves the same one with LAPACK). Shift-invert about
``sigma`` turns the eigenvalues nearest it into the largest of ``(A - sigma B)^-1 B``, which ARPACK finds
from one sparse LU factorisation (SuperLU): a shaft's stiffness is banded, so the factor stays sparse and
the cost grows about linearly with the number of elements, where the dense solve grows with its cube.
"""

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from hil.spec import SpecError

SHIFTS_RAD_S = (0.0, -0.6180339887498949, -7.38905609893065)  # tried in turn: a free rotor's rigid-body
# poles sit at 0 and at -alpha (mass-proportional damping), so the retries are no round numbers
BACKWARD_ERROR_LIMIT = 1e-8  # a pair is accepted when ||A x - l B x|| <= this x (||A|| + |l| ||B||) ||x||


class SparseSolveError(SpecError):
    """The sparse eigensolver found no trustworthy pairs (a singular or nearly singular shift at every try)."""


def first_order_pencil(mass, damping, stiffness):
    """(A, B) as sparse CSC arrays (2n, 2n) from sparse (n, n) mass, damping (incl. gyroscopics) and stiffness."""
    n = mass.shape[0]
    identity = scipy.sparse.identity(n, format="csc")
    a = scipy.sparse.block_array([[None, identity], [-stiffness, -damping]], format="csc")
    b = scipy.sparse.block_array([[identity, None], [None, mass]], format="csc")
    return a, b


def backward_errors(a, b, values, vectors):
    """(k,) ||A x - l B x|| / ((||A|| + |l| ||B||) ||x||) of eigenpairs (values (k,), vectors (size, k)), 1-norms
    of the matrices."""
    norm_a, norm_b = scipy.sparse.linalg.norm(a, 1), scipy.sparse.linalg.norm(b, 1)
    residual = np.linalg.norm(a @ vectors - (b @ vectors) * values, axis=0)
    return residual / ((norm_a + np.abs(values) * norm_b) * np.linalg.norm(vectors, axis=0))


def eigenpairs_near(mass, damping, stiffness, k):
    """The ``k`` eigenvalues (complex, rad/s) of the pencil nearest 0 and their displacement parts (n, k).

    ``mass``, ``damping``, ``stiffness``: sparse (n, n). Without damping (no entry in ``damping``: an
    undamped shaft at rest) the problem is the symmetric K v = w^2 M v, solved as such (the first-order
    pencil's eigenvalues +-i w come in degenerate pairs there, on which Arnoldi converges badly), and each
    w gives the pair +-i w. Each shift of :data:`SHIFTS_RAD_S` is tried until the factorisation is regular
    and every pair's backward error is below :data:`BACKWARD_ERROR_LIMIT` (a free rotor makes the pencil
    singular at 0); :class:`SparseSolveError` when none is.
    """
    if damping.count_nonzero() == 0:
        return _undamped_pairs(mass, stiffness, k)
    a, b = first_order_pencil(mass, damping, stiffness)
    size = a.shape[0]
    k = int(min(k, size - 2))
    worst = None
    for sigma in SHIFTS_RAD_S:
        try:
            lu = scipy.sparse.linalg.splu((a - sigma * b).tocsc())
            inverse = scipy.sparse.linalg.LinearOperator((size, size), matvec=lu.solve, dtype=float)
            values, vectors = scipy.sparse.linalg.eigs(a, k=k, M=b, sigma=sigma, OPinv=inverse,
                                                       ncv=min(size - 1, max(2 * k + 1, 40)))
        except (RuntimeError, scipy.sparse.linalg.ArpackNoConvergence):  # exactly singular, or no convergence
            continue
        errors = backward_errors(a, b, values, vectors)
        if np.all(errors <= BACKWARD_ERROR_LIMIT):
            return values, vectors[: size // 2]
        worst = float(errors.max())
    raise SparseSolveError(f"the sparse eigensolver found no trustworthy modes (shifts {', '.join(f'{s:g}' for s in SHIFTS_RAD_S)} "
                           f"rad/s: singular, not converged" + (f", or a backward error up to {worst:.2g}" if worst else "")
                           + "): is a body of the model free (no bearing, no connection to ground)?")


def _undamped_pairs(mass, stiffness, k):
    """The undamped problem K v = w^2 M v by symmetric shift-invert Lanczos: (2 m,) eigenvalues +-i w and
    their shapes, m = ceil(k / 2); the shifts of :data:`SHIFTS_RAD_S` as squares (rad/s)^2, negative."""
    n = mass.shape[0]
    count = int(min((k + 1) // 2, n - 2))
    norm_k, norm_m = scipy.sparse.linalg.norm(stiffness, 1), scipy.sparse.linalg.norm(mass, 1)
    for sigma in SHIFTS_RAD_S:
        shift = -sigma * sigma
        try:
            lu = scipy.sparse.linalg.splu((stiffness - shift * mass).tocsc())
            inverse = scipy.sparse.linalg.LinearOperator((n, n), matvec=lu.solve, dtype=float)
            squares, shapes = scipy.sparse.linalg.eigsh(stiffness, k=count, M=mass, sigma=shift, OPinv=inverse,
                                                        ncv=min(n - 1, max(2 * count + 1, 40)))
        except (RuntimeError, scipy.sparse.linalg.ArpackNoConvergence):
            continue
        residual = np.linalg.norm(stiffness @ shapes - (mass @ shapes) * squares, axis=0)
        if np.all(residual <= BACKWARD_ERROR_LIMIT * (norm_k + np.abs(squares) * norm_m)
                  * np.linalg.norm(shapes, axis=0)):
            w = np.sqrt(np.abs(squares)) * np.where(squares >= 0, 1.0, 1j)  # a negative square: an unstable pair
            return np.concatenate([1j * w, -1j * w]), np.hstack([shapes, shapes]).astype(complex)
    raise SparseSolveError("the sparse eigensolver found no trustworthy modes of the undamped model: is a body of "
                           "the model free (no bearing, no connection to ground)?")
