import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def assert_samples_equal(actual, reference, rtol=1e-12):
    """Sample-by-sample equality to ``rtol`` of the reference's peak magnitude.

    Relative to the peak rather than to each sample: a sample near a zero
    crossing has no meaningful relative error, and the kernels' summation
    order (the FIRs' transposed form, for one) differs from a reference's by
    rounding only.
    """
    actual = np.asarray(actual)
    reference = np.asarray(reference)
    assert actual.shape == reference.shape
    scale = np.max(np.abs(reference))
    assert scale > 0
    error = np.max(np.abs(actual - reference)) / scale
    assert error <= rtol, f"max deviation {error:.3g} of peak exceeds {rtol:g}"


def assert_chunked_equals_whole(filter_samples, make_state, x, cuts):
    """Filtering ``x`` in pieces split at ``cuts`` with one carried state equals one pass."""
    whole = filter_samples(x, None)
    state = make_state()
    bounds = [0, *sorted(cuts), x.shape[0]]
    pieces = [filter_samples(x[a:b], state) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    np.testing.assert_array_equal(np.concatenate(pieces), whole)
