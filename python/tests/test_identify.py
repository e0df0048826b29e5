"""washout.identify and washout.compare on data simulated independently with scipy (a known ARMAX
plant under output feedback): the identified model's poles, Markov parameters, predictor poles
and innovation variance against the truth; the several-experiments and time-series forms; the
held-out comparison's spectral radii against numpy."""

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import chi2

import washout
from reference import markov, pole_distance, rel

# The plant a(q) y = b(q) u + c(q) e under u = −g y + r, r and e white (cf. bench/ssarx_sim.py):
# poles 0.95 e^{±0.4j}, b = 0.5 q⁻¹ − 0.25 q⁻², c = 1 − 0.5 q⁻¹, g = 0.4, σ_e = 0.1.
POLE = 0.95 * np.exp(0.4j)
A_POLY = np.real(np.poly([POLE, np.conj(POLE)]))
B_POLY = np.array([0.0, 0.5, -0.25])
C_POLY = np.array([1.0, -0.5])
GAIN = 0.4
E_STD = 0.1


def closed_loop_record(samples, seed):
    """(u, y) of the closed loop (a + g b) y = b r + c e, u = −g y + r (exact, by lfilter)."""
    rng = np.random.default_rng(seed)
    r = rng.standard_normal(samples)
    e = E_STD * rng.standard_normal(samples)
    acl = A_POLY + GAIN * B_POLY
    y = lfilter(B_POLY, acl, r) + lfilter(np.r_[C_POLY, 0.0], acl, e)
    return -GAIN * y + r, y


def true_impulse(count):
    """h(1..count) of b/a: the Markov parameters C Aⁱ B, i = 0..count−1, of the plant."""
    return lfilter(B_POLY, A_POLY, np.r_[1.0, np.zeros(count)])[1:]


@pytest.fixture(scope="module")
def record():
    return closed_loop_record(4000, seed=42)


@pytest.mark.parametrize("refine", ["pem", "none"])
def test_identify_recovers_a_known_closed_loop_plant(record, refine):
    u, y = record
    m = washout.identify(u, y, order=2, dt=0.05, focus="prediction", refine=refine, feedthrough=False)
    assert isinstance(m, washout.Model) and isinstance(m, washout.StateSpace)
    assert (m.nstates, m.ninputs, m.noutputs, m.dt) == (2, 1, 1, 0.05)
    assert m.k.shape == (2, 1) and m.noise_cov.shape == (1, 1)
    # Plant poles, predictor poles (eig(A − KC) = roots of c: 0.5 and 0 for a 2nd-order model),
    # the innovation variance and the impulse response, against the truth.
    assert pole_distance(m.poles(), [POLE, np.conj(POLE)]) < 0.01
    assert pole_distance(np.linalg.eigvals(m.a - m.k @ m.c), [0.5, 0.0]) < 0.05
    assert abs(m.noise_cov[0, 0] - E_STD**2) < 0.1 * E_STD**2
    h = true_impulse(10)
    assert np.abs(markov(m.a, m.b, m.c, 10).ravel() - h).max() < 0.02 * np.abs(h).max()
    assert np.all(m.d == 0)
    rep = m.report
    assert rep.focus == "prediction" and rep.order == 2 and rep.samples == 4000
    assert pole_distance(rep.poles, np.linalg.eigvals(m.a)) < 1e-12
    assert rep.model_stable and rep.residual_white and rep.cross_ok
    assert len(rep.fit_prediction) == 1 and 0 < rep.fit_prediction[0] <= 100


def test_automatic_order_and_feedthrough(record):
    u, y = record
    m = washout.identify(u, y, dt=0.05, max_order=6)
    assert m.nstates == 2 and m.report.order == 2
    assert pole_distance(m.poles(), [POLE, np.conj(POLE)]) < 0.02
    # The plant has no direct term: an estimated D is at the noise level.
    assert np.abs(m.d).max() < 0.01


def test_one_step_predictor_residuals_are_the_innovations(record):
    # Run the identified predictor x̂⁺ = A x̂ + B u + K (y − C x̂) in numpy: the residuals are
    # (nearly) white with the variance noise_cov.
    u, y = record
    m = washout.identify(u, y, order=2, dt=0.05, focus="prediction")
    x = np.zeros(2)
    res = np.zeros(len(y))
    for t in range(len(y)):
        res[t] = y[t] - (m.c @ x)[0] - m.d[0, 0] * u[t]
        x = m.a @ x + m.b[:, 0] * u[t] + m.k[:, 0] * res[t]
    res = res[100:] - res[100:].mean()
    assert abs(res.var() - m.noise_cov[0, 0]) < 0.05 * m.noise_cov[0, 0]
    acf = np.array([res[:-k] @ res[k:] for k in range(1, 11)]) / (res @ res)
    assert np.abs(acf).max() < 3 / np.sqrt(len(res))


def test_a_list_with_one_experiment_equals_the_arrays(record):
    u, y = record
    a = washout.identify(u, y, order=2, dt=0.05)
    b = washout.identify([(u, y)], order=2, dt=0.05)
    c = washout.identify(u[:, None], y[:, None], order=2, dt=0.05)
    d = washout.identify(list(u), list(y), order=2, dt=0.05)
    for other in [b, c, d]:
        for x, z in [(a.a, other.a), (a.b, other.b), (a.c, other.c), (a.k, other.k), (a.noise_cov, other.noise_cov)]:
            np.testing.assert_array_equal(x, z)


def test_several_experiments(record):
    u, y = record
    u2, y2 = closed_loop_record(3000, seed=7)
    m = washout.identify([(u, y), (u2, y2)], order=2, dt=0.05, focus="prediction")
    assert m.report.experiments == 2 and m.report.samples == len(u) + len(u2)
    assert pole_distance(m.poles(), [POLE, np.conj(POLE)]) < 0.01
    # With nothing chosen on held-out data (the last experiment is the held-out one), the
    # order of the experiments does not matter.
    fixed = dict(order=2, past=10, future=10, feedthrough=False, dt=0.05, focus="prediction")
    same = washout.identify([(u, y), (u2, y2)], **fixed)
    swapped = washout.identify([(u2, y2), (u, y)], **fixed)
    assert pole_distance(swapped.poles(), same.poles()) < 1e-12
    assert rel(swapped.noise_cov, same.noise_cov) < 1e-12


def test_a_time_series_model_without_input():
    # y = e / (1 − 0.8 q⁻¹): an AR(1) innovation model, pole 0.8, K C = 0.8 (predictor pole 0).
    rng = np.random.default_rng(3)
    e = 0.2 * rng.standard_normal(3000)
    y = lfilter([1.0], [1.0, -0.8], e)
    m = washout.identify(None, y, order=1, dt=0.1)
    assert m.ninputs == 0 and m.b.shape == (1, 0)
    assert abs(m.poles()[0] - 0.8) < 0.03
    assert abs(np.linalg.eigvals(m.a - m.k @ m.c)[0]) < 0.05
    assert abs(m.noise_cov[0, 0] - 0.04) < 0.004


def test_two_inputs_two_outputs():
    # A known 2×2 stable plant in open loop, no noise model (K = 0 truth, small output noise).
    rng = np.random.default_rng(9)
    a = np.array([[0.8, 0.2, 0.0], [-0.2, 0.8, 0.0], [0.0, 0.0, 0.5]])
    b = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, -1.0]])
    c = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]])
    n = 3000
    u = rng.standard_normal((n, 2))
    x = np.zeros(3)
    y = np.zeros((n, 2))
    for t in range(n):
        y[t] = c @ x + 0.01 * rng.standard_normal(2)
        x = a @ x + b @ u[t]
    m = washout.identify(u, y, order=3, dt=0.02)
    assert (m.ninputs, m.noutputs, m.nstates) == (2, 2, 3)
    assert pole_distance(m.poles(), np.linalg.eigvals(a)) < 0.01
    assert rel(markov(m.a, m.b, m.c, 8), markov(a, b, c, 8)) < 0.01


def test_compare_spectral_radii_and_fits(record):
    u, y = record
    m = washout.identify(u[:3000], y[:3000], order=2, dt=0.05, focus="prediction", feedthrough=False)
    cmp = washout.compare(m, u[3000:], y[3000:], horizons=[1, 5])
    assert cmp.samples == 1000 and cmp.lengths == [1000]
    assert abs(cmp.spectral_radius - np.abs(np.linalg.eigvals(m.a)).max()) < 1e-12
    assert abs(cmp.predictor_spectral_radius - np.abs(np.linalg.eigvals(m.a - m.k @ m.c)).max()) < 1e-12
    assert cmp.model_stable and cmp.predictor_stable
    assert sorted(cmp.prediction_fit) == [1, 5]
    fit1, fit5 = cmp.prediction_fit[1][0], cmp.prediction_fit[5][0]
    # The one-step predictor fits better than five steps ahead, both well below 100 % (noise).
    assert 0 < fit5 < fit1 < 100
    # The one-step fit against numpy: 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) with the predictor run from
    # x = 0 on the held-out part (its start-up differs from the estimated initial state of
    # compare, so only to a few tenths of a percent).
    uh, yh = u[3000:], y[3000:]
    x = np.zeros(2)
    yhat = np.zeros(len(yh))
    for t in range(len(yh)):
        yhat[t] = (m.c @ x)[0]
        x = m.a @ x + m.b[:, 0] * uh[t] + m.k[:, 0] * (yh[t] - yhat[t])
    fit = 100 * (1 - np.linalg.norm(yh[50:] - yhat[50:]) / np.linalg.norm(yh[50:] - yh[50:].mean()))
    assert abs(fit - fit1) < 1.0
    # Ljung–Box on the held-out residuals: the 99 % critical value of χ²(25) (scipy), and Q
    # well inside the 99.99 % one for the true model order (the 1 % test itself fails by
    # chance in 1 % of records, as it does for this one).
    (q, crit), = cmp.ljung_box
    assert abs(crit - chi2.ppf(0.99, 25)) < 0.05
    assert q < chi2.ppf(0.9999, 25)
    assert cmp.cross_ok


def test_compare_accepts_a_plain_state_space_with_k_zero(record, stable_plant):
    u, y = record
    cmp = washout.compare(washout.StateSpace(stable_plant.a, stable_plant.b, stable_plant.c, stable_plant.d, dt=0.05), u, y)
    assert abs(cmp.predictor_spectral_radius - cmp.spectral_radius) < 1e-15


def test_comparison_repr_is_python(record):
    u, y = record
    m = washout.identify(u, y, order=2, dt=0.05)
    text = repr(washout.compare(m, u, y))
    assert "Some(" not in text
