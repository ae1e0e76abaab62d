"""Is the location told apart from the other candidates by more than the data's noise?

The location is the candidate of smallest relative residual rho (thesis eq.
5.31; WLS: its weighted form); a margin (second-smallest over smallest) near
1 says another candidate explains the data about as well, and the noise of
the phasors could have swapped them. This module turns that into a test with
a stated false-location rate.

**The noise, from the data.** An observation y_i = case - reference (one
speed, one sensor) is the difference of two means, of n_case and n_ref
phasor windows, so its noise variance is sigma_0^2 c_i with c_i = 1/n_case +
1/n_ref (the same sensor noise in every window). sigma_0^2 is estimated from
what the best candidate p leaves unexplained: sum w_i |e_p,i|^2 / c_i over
(m_w - 1), its weights w (1 for LS; WLS's Huber weights keep an outlier out
of it), m_w = sum w observations less the one complex unknown. Whatever the
model does not explain (its own error, a second unbalance) counts as noise
here, which makes the test less sure; but such an error is not independent
noise, and repeated coherently over many observations it can still make a
wrong candidate look separated (below).

**Separation.** For candidate q with weights w, residual e_q = y - a_q u_q and
Y_q = sum w |y|^2, rho_q^2 = sum w |e_q|^2 / Y_q. To first order in a
perturbation n of y (the normal equations take out the change of u_q)
d rho_q^2 = 2 Re sum conj(g_q,i) n_i with g_q = w (e_q - rho_q^2 y) / Y_q, so
for independent circular noise of variances sigma_i^2 the difference of two
candidates' rho^2 has variance 2 sum |g_q,i - g_p,i|^2 sigma_i^2. Its
z = (rho_q^2 - rho_p^2) / std says by how many standard deviations of the
noise candidate q is worse than the best p. The location is reported when
every other candidate's z clears the one-sided quantile 1 - alpha / (K - 1)
(Bonferroni over the K - 1 competitors) of Student's t with 2 (m_w - 1)
degrees of freedom (sigma_0 is estimated from as many real numbers): the
probability that the noise alone makes a wrong candidate look separated is
then about alpha (FALSE_LOCATION_RATE, 1 %) or less.

**Errors that are not noise.** A systematic error (the model's, or a
run-up's phasors against the model's steady state) is not independent from
one observation to the next: it repeats coherently, so many observations
make a small systematic difference of residuals look significant (a 60 s
run-up 4000 -> 8000 rpm read as independent noise: ring1 6.7 standard
deviations from ring2, where ring2 held the unbalance). Where there are at
least CORRELATED_MIN_POINTS operating points, the noise's covariance is
estimated from the best candidate's residual instead: across the sensors of
a point (their n x n covariance S, from the points' residuals) and along
the speeds (the lag-1 correlation r of neighbouring points' residuals, each
product normalised so that a few large points do not decide it, and the
normalised mean mapped back to the correlation it has for Gaussian pairs;
complex, as a systematic error's phase may turn from point to point; |r|
at most MAX_CORRELATION; an AR(1) over the points in speed order), so that the
difference has variance 2 Re sum_kl |r|^|k-l| e^(i arg(r) (k-l)) sqrt(c_k
c_l) d_k^H S d_l (d_k: the gradients' difference at point k), and the
degrees of freedom shrink by (1 - |r|) / (1 + |r|). A covariance estimated
from few points can make a difference look noise-free that is not, so the
larger of that variance and the independent model's (the same noise power)
is taken: the test is never surer than under independent noise. With fewer points such an error cannot be told from
noise, and the independent model above applies. tests/diag/test_separation.py
checks the variance and the rate by Monte Carlo.
"""

from dataclasses import dataclass

import numpy as np
from scipy.special import hyp2f1, stdtrit

FALSE_LOCATION_RATE = 0.01
CORRELATED_MIN_POINTS = 6  # below, no covariance across sensors and speeds is estimated
MAX_CORRELATION = 0.95


def threshold(candidates, freedom, false_location_rate=FALSE_LOCATION_RATE):
    """The z every competitor must clear: Student's t quantile 1 - rate / (candidates - 1) at ``freedom``
    degrees of freedom (Bonferroni over the competitors)."""
    return float(stdtrit(freedom, 1.0 - false_location_rate / max(int(candidates) - 1, 1)))


@dataclass(frozen=True)
class Separation:
    """The test's outcome: ``z`` per candidate (in candidate order; the best's is 0), the ``threshold`` every
    competitor's must clear (NaN without a noise estimate), the ``runner_up`` (index of the competitor of
    smallest z), ``located`` (every competitor's z >= threshold; None: too few observations to estimate the
    noise), ``noise_relative`` (the noise's rms over the observations' rms), ``freedom`` (the noise
    estimate's degrees of freedom) and ``correlation`` (r along the speeds; None: the noise taken as
    independent, fewer than CORRELATED_MIN_POINTS points)."""

    z: tuple
    threshold: float
    runner_up: int
    located: object
    noise_relative: float
    freedom: float
    correlation: object

    @property
    def runner_up_z(self):
        return self.z[self.runner_up]


def fits(rows, y, estimates):
    """(rho^2 (candidates,), gradients g_q (candidates, m), residuals e_q (candidates, m)) of each candidate's
    estimate with its weights (see the module's text)."""
    rows = np.asarray(rows, dtype=complex)
    y = np.asarray(y, dtype=complex)
    rho2 = np.empty(len(estimates))
    gradients = np.empty((len(estimates), y.size), dtype=complex)
    residuals = np.empty((len(estimates), y.size), dtype=complex)
    for q, (a, estimate) in enumerate(zip(rows, estimates)):
        w = np.asarray(estimate.weights, dtype=float)
        residuals[q] = y - a * estimate.unbalance
        total = np.sum(w * np.abs(y) ** 2)
        rho2[q] = np.sum(w * np.abs(residuals[q]) ** 2) / total
        gradients[q] = w * (residuals[q] - rho2[q] * y) / total
    return rho2, gradients, residuals


def noise_covariance(residual, windows_factor, weights, points):
    """(S (n, n): the sensors' noise covariance E[n_i conj(n_j)] per unit windows factor, r: the lag-1
    correlation along the points (complex: a systematic error's phase may turn from point to point) or None,
    observations: the complex observations less the unknown) from the best candidate's ``residual`` (m,) of
    ``points`` points of n = m / points sensors each. With fewer than CORRELATED_MIN_POINTS points:
    S = sigma_0^2 I and r None (independent noise)."""
    observations = float(np.sum(weights)) - 1.0
    n = residual.size // points
    whitened = (np.sqrt(weights) * residual / np.sqrt(windows_factor)).reshape(points, n)
    power = float(np.sum(np.abs(whitened) ** 2))
    if points < CORRELATED_MIN_POINTS:
        return np.eye(n) * power / observations, None, observations
    covariance = whitened.T @ whitened.conj() * n / observations  # trace / n: sigma_0^2
    # the lag-1 products normalised point by point, so that a few large points (a resonance) do not decide
    # it; for circular Gaussian pairs of correlation rho their mean is phase_mean(|rho|) e^(i arg rho), less
    # than rho, so its modulus is mapped back through that function
    products = whitened[1:] * np.conj(whitened[:-1])
    sizes = np.abs(whitened[1:]) * np.abs(whitened[:-1])
    used = sizes > 0
    mean = complex(np.mean(products[used] / sizes[used])) if np.any(used) else 0j
    r = correlation_from_phase_mean(abs(mean)) * np.exp(1j * np.angle(mean))
    return covariance, complex(r), observations


def phase_mean(rho):
    """E[z1 conj(z2) / |z1 z2|] of two circular complex Gaussians of correlation ``rho`` (real, 0..1):
    (pi / 4) rho 2F1(1/2, 1/2; 2; rho^2), from 0 at 0 to 1 at 1."""
    return np.pi / 4.0 * rho * hyp2f1(0.5, 0.5, 2.0, rho * rho)


def correlation_from_phase_mean(mean):
    """The correlation (0..MAX_CORRELATION) whose :func:`phase_mean` is ``mean`` (bisection; monotonic)."""
    if mean >= phase_mean(MAX_CORRELATION):
        return MAX_CORRELATION
    low, high = 0.0, MAX_CORRELATION
    for _ in range(50):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if phase_mean(middle) < mean else (low, middle)
    return 0.5 * (low + high)


def difference_variance(difference, windows_factor, covariance, r, points):
    """The variance (candidates,) of rho_q^2 - rho_best^2 to first order: ``difference`` (candidates, m) the
    gradients' difference g_q - g_best; the noise of sensor i at point k and sensor j at point l has
    covariance E[n_ki conj(n_lj)] = S_ij sqrt(c_k c_l) |r|^|k - l| exp(i arg(r) (k - l)) (r None: 0 off
    the diagonal)."""
    count, m = difference.shape
    n = m // points
    scaled = (difference * np.sqrt(windows_factor)).reshape(count, points, n)
    steps = np.subtract.outer(np.arange(points), np.arange(points))  # k - l
    along = np.eye(points) if r is None else abs(r) ** np.abs(steps) * np.exp(1j * np.angle(r) * steps)
    # the variance of 2 Re sum conj(d) n for circular noise: 2 sum conj(d_ki) E[n_ki conj(n_lj)] d_lj
    quadratic = np.sum((np.conj(scaled) @ covariance) * (along @ scaled), axis=(1, 2))  # two small products
    return 2.0 * np.real(quadratic)


def separation(rows, y, estimates, windows_factor, points, false_location_rate=FALSE_LOCATION_RATE):
    """The :class:`Separation` of a localisation.

    rows (candidates, m): the model rows a_q; y (m,): the observations, ``points`` operating points of m /
    points sensors each, in order of speed; ``estimates``: diag.estimation.Estimate per candidate (its
    unbalance and weights), in the rows' order; windows_factor (m,): c_i = 1/n_case + 1/n_ref of each
    observation's point.
    """
    rows = np.asarray(rows, dtype=complex)
    y = np.asarray(y, dtype=complex)
    factor = np.asarray(windows_factor, dtype=float)
    count = len(estimates)
    rho2, gradients, residuals = fits(rows, y, estimates)
    best = int(np.argmin(rho2))
    others = [q for q in range(count) if q != best]
    weights = np.asarray(estimates[best].weights, dtype=float)
    if not others or float(np.sum(weights)) - 1.0 <= 0:
        z = np.full(count, np.nan)
        z[best] = 0.0
        runner_up = min(others, key=lambda q: rho2[q]) if others else best
        return Separation(tuple(float(v) for v in z), float("nan"), runner_up, None if others else True,
                          float("nan"), 0.0, None)
    covariance, r, observations = noise_covariance(residuals[best], factor, weights, points)
    variance = difference_variance(gradients - gradients[best], factor, covariance, r, points)
    if r is not None:  # never surer than independent noise of the same power: the larger variance decides
        independent = np.eye(covariance.shape[0]) * np.real(np.trace(covariance)) / covariance.shape[0]
        variance = np.maximum(variance, difference_variance(gradients - gradients[best], factor, independent,
                                                            None, points))
    std = np.sqrt(np.maximum(variance, 0.0))
    worse = rho2 - rho2[best]
    # no noise on a difference (a noise-free fit, or two candidates alike): told apart iff it is one
    z = np.where(std > 0, worse / np.where(std > 0, std, 1.0), np.where(worse > 0, np.inf, 0.0))
    z[best] = 0.0
    freedom = max(2.0 * observations * (1.0 if r is None else (1.0 - abs(r)) / (1.0 + abs(r))), 1.0)
    limit = threshold(count, freedom, false_location_rate)
    runner_up = min(others, key=lambda q: z[q])
    rms = float(np.sqrt(np.mean(np.abs(y) ** 2)))
    noise_rms = float(np.sqrt(np.real(np.trace(covariance)) / covariance.shape[0] * np.mean(factor)))
    return Separation(tuple(float(v) for v in z), limit, runner_up, bool(z[runner_up] >= limit),
                      noise_rms / rms if rms > 0 else float("nan"), freedom, None if r is None else abs(r))


def location_words(result):
    """``location ring2 (margin 42.33)``, or ``not located (best ring2, margin 1.02)`` where the separation
    test failed, for a diagnosis result (diag.pipeline.diagnose_points)."""
    margin = "inf" if result["margin"] is None else f"{result['margin']:.2f}"  # None: JSON's stand-in for inf
    if result.get("located") is False:
        return f"not located (best {result['location']}, margin {margin})"
    return f"location {result['location']} (margin {margin})"


def separation_line(result):
    """One line saying how far the location stands from its nearest competitor against what it needs."""
    told = result["separation"]
    if result.get("located") is None:
        return "location not tested: too few observations to estimate their noise"
    if told["runner_up"] == result["location"]:
        return f"located: {result['location']} is the only candidate"
    note = "" if told["correlation"] is None else (
        f" (the noise estimated across sensors and speeds, r = {told['correlation']:.2f})")
    if told["threshold"] is None:
        return "location not tested: the noise estimate is not finite"
    needed = f"{told['threshold']:.2f} needed for a {told['false_location_rate'] * 100:g} % false-location rate"
    if told["z"] is None:  # no noise reaches the difference: a noise-free fit
        return f"located: {result['location']} told apart from {told['runner_up']} beyond any noise (a noise-free fit)"
    if result["located"]:
        return (f"located: {result['location']} told apart from {told['runner_up']} by {told['z']:.2f} standard "
                f"deviations of the noise{note}; {needed}")
    return (f"not located: {told['runner_up']} explains the data about as well as {result['location']}: "
            f"{told['z']:.2f} standard deviations of the noise apart{note}, {needed}; each candidate's estimate "
            "is below")
