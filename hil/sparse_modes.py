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

SINGULAR_RETRY_SHIFT_RAD_S = -1.0  # a free rotor's rigid-body modes make A singular at 0: shift off them


def first_order_pencil(mass, damping, stiffness):
    """(A, B) as sparse CSC arrays (2n, 2n) from sparse (n, n) mass, damping (incl. gyroscopics) and stiffness."""
    n = mass.shape[0]
    identity = scipy.sparse.identity(n, format="csc")
    a = scipy.sparse.block_array([[None, identity], [-stiffness, -damping]], format="csc")
    b = scipy.sparse.block_array([[identity, None], [None, mass]], format="csc")
    return a, b


def eigenpairs_near(mass, damping, stiffness, k, sigma=0.0):
    """``k`` eigenvalues (complex, rad/s) of the pencil nearest ``sigma`` and their displacement parts (n, k).

    ``mass``, ``damping``, ``stiffness``: sparse (n, n). Without damping (no entry in ``damping``: an
    undamped shaft at rest) the problem is the symmetric K v = w^2 M v, solved as such (the first-order
    pencil's eigenvalues +-i w come in degenerate pairs there, on which Arnoldi converges badly), and each
    w gives the pair +-i w. Retries once about :data:`SINGULAR_RETRY_SHIFT_RAD_S` when the shifted matrix
    is singular (a free-free model at sigma 0). ValueError when ARPACK does not converge.
    """
    if damping.count_nonzero() == 0:
        return _undamped_pairs(mass, stiffness, k, sigma)
    a, b = first_order_pencil(mass, damping, stiffness)
    size = a.shape[0]
    k = int(min(k, size - 2))
    lu, sigma = _factor(lambda shift: (a - shift * b).tocsc(), sigma)
    inverse = scipy.sparse.linalg.LinearOperator((size, size), matvec=lu.solve, dtype=float)
    try:
        values, vectors = scipy.sparse.linalg.eigs(a, k=k, M=b, sigma=sigma, OPinv=inverse,
                                                   ncv=min(size - 1, max(2 * k + 1, 40)))
    except scipy.sparse.linalg.ArpackNoConvergence as error:
        raise ValueError(f"the sparse eigensolver did not converge on the lowest {k} eigenvalues: {error}") from None
    return values, vectors[: size // 2]


def _factor(shifted, sigma):
    """(SuperLU of shifted(sigma), sigma), retried at the singular-retry shift once."""
    try:
        return scipy.sparse.linalg.splu(shifted(sigma)), sigma
    except RuntimeError:  # exactly singular
        return scipy.sparse.linalg.splu(shifted(SINGULAR_RETRY_SHIFT_RAD_S)), SINGULAR_RETRY_SHIFT_RAD_S


def _undamped_pairs(mass, stiffness, k, sigma):
    """The undamped problem K v = w^2 M v by symmetric shift-invert Lanczos: (2 m,) eigenvalues +-i w and
    their shapes, m = ceil(k / 2)."""
    n = mass.shape[0]
    count = int(min((k + 1) // 2, n - 2))
    lu, shift = _factor(lambda s: (stiffness - s * mass).tocsc(), sigma * abs(sigma))
    inverse = scipy.sparse.linalg.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    try:
        squares, shapes = scipy.sparse.linalg.eigsh(stiffness, k=count, M=mass, sigma=shift, OPinv=inverse,
                                                    ncv=min(n - 1, max(2 * count + 1, 40)))
    except scipy.sparse.linalg.ArpackNoConvergence as error:
        raise ValueError(f"the sparse eigensolver did not converge on the lowest {count} modes: {error}") from None
    w = np.sqrt(np.abs(squares)) * np.where(squares >= 0, 1.0, 1j)  # a negative square: an unstable real pair
    return np.concatenate([1j * w, -1j * w]), np.hstack([shapes, shapes]).astype(complex)
