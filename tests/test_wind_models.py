"""Wind-field scenarios: exact values, seeded determinism and Dryden statistics."""

import json
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from uav_payload_env.wind.models import (
    KNOT,
    WIND_PRESETS,
    ConstantWind,
    DiscreteGust,
    DrydenTurbulence,
    RandomConstantWind,
    SumWind,
    WindModel,
    low_altitude_turbulence,
    make_wind,
    van_loan_discretize,
)

POINTS = np.array([[0.0, 0.0, -10.0], [0.3, -0.2, -9.0], [5.0, 4.0, -1.0]])


def run(model, seed, dt, steps, positions=POINTS):
    """Reset ``model`` with ``seed`` and sample ``steps`` steps: shape (steps, n, 3)."""
    model.reset(np.random.default_rng(seed), dt)
    return np.array([model.sample(k * dt, positions) for k in range(steps)])


# --------------------------------------------------------------------------------------------
# Constant, random constant, sum
# --------------------------------------------------------------------------------------------


def test_constant_wind_is_exact_everywhere():
    model = ConstantWind((2.0, 1.0, -0.5))
    samples = run(model, seed=0, dt=0.01, steps=20)
    assert samples.shape == (20, 3, 3)
    # Exact: the velocity is copied, no arithmetic.
    assert np.array_equal(samples, np.broadcast_to([2.0, 1.0, -0.5], samples.shape))
    assert np.array_equal(ConstantWind().velocity, [2.0, 1.0, 0.0])


def test_random_constant_draws_within_ranges_and_stays_constant():
    model = RandomConstantWind((1.0, 8.0), (30.0, 120.0), (-1.0, 0.5))
    speeds, headings = [], []
    for seed in range(200):
        samples = run(model, seed, dt=0.01, steps=5)
        assert np.array_equal(samples, np.broadcast_to(samples[0, 0], samples.shape))
        velocity = samples[0, 0]
        speeds.append(math.hypot(velocity[0], velocity[1]))
        headings.append(math.degrees(math.atan2(velocity[1], velocity[0])))
        assert -1.0 <= velocity[2] <= 0.5
    # 1e-12: speed and heading are recovered from cos/sin products, exact to a few ulps.
    assert min(speeds) >= 1.0 - 1e-12 and max(speeds) <= 8.0 + 1e-12
    assert min(headings) >= 30.0 - 1e-9 and max(headings) <= 120.0 + 1e-9
    # 200 uniform draws cover most of each range (a gap of 1/4 of it has chance 0.75^200).
    assert max(speeds) - min(speeds) > 0.75 * 7.0
    assert max(headings) - min(headings) > 0.75 * 90.0


def test_random_constant_seeds():
    model = RandomConstantWind()
    first = run(model, seed=3, dt=0.01, steps=1)
    assert np.array_equal(first, run(model, seed=3, dt=0.01, steps=1))
    assert not np.array_equal(first, run(model, seed=4, dt=0.01, steps=1))


def test_random_constant_fixed_values():
    model = RandomConstantWind(speed_range=5.0, direction_range_deg=90.0, vertical_range=-1.0)
    # 1e-15: cos(pi / 2) is 6e-17, not 0.
    np.testing.assert_allclose(run(model, 0, 0.01, 1)[0, 0], [0.0, 5.0, -1.0], atol=1e-15)


def test_sum_of_constants_is_the_sum():
    model = SumWind(ConstantWind((1.0, 2.0, 3.0)), ConstantWind((-0.5, 0.25, 1.0)))
    samples = run(model, seed=0, dt=0.01, steps=3)
    # Exact: the sums are representable in binary floating point.
    assert np.array_equal(samples, np.broadcast_to([0.5, 2.25, 4.0], samples.shape))


def test_sum_resets_components_in_order_with_the_same_rng():
    first, second = RandomConstantWind(), DiscreteGust()
    total = run(SumWind(first, second), seed=11, dt=0.01, steps=1)
    rng = np.random.default_rng(11)
    a, b = RandomConstantWind(), DiscreteGust()
    a.reset(rng, 0.01)
    b.reset(rng, 0.01)
    assert np.array_equal(total[0], a.sample(0.0, POINTS) + b.sample(0.0, POINTS))


# --------------------------------------------------------------------------------------------
# Discrete gust
# --------------------------------------------------------------------------------------------


def test_gust_profile_matches_hand_computed_one_minus_cosine():
    # V_m = 4 m/s toward +j, onset 3 s, duration 2 s: v = 2 (1 - cos(pi (t - 3))).
    model = DiscreteGust(amplitude_range=4.0, onset_range=3.0, duration_range=2.0, direction_range_deg=90.0)
    model.reset(np.random.default_rng(0), 0.01)
    hand = {
        0.0: 0.0,
        2.99: 0.0,
        3.0: 0.0,
        3.5: 2.0,  # 2 (1 - cos(pi / 2))
        3.0 + 2.0 / 3.0: 3.0,  # 2 (1 - cos(2 pi / 3)) = 2 * 1.5
        4.0: 4.0,  # peak V_m at mid time
        4.5: 2.0,
        5.0: 0.0,
        5.01: 0.0,
        20.0: 0.0,
    }
    for t, speed in hand.items():
        wind = model.sample(t, POINTS)
        # 1e-14: a few ulps of cos and of cos(pi / 2) = 6e-17 times 4 m/s.
        np.testing.assert_allclose(wind, np.tile([0.0, speed, 0.0], (3, 1)), atol=1e-14)


def test_gust_is_c1_at_its_ends():
    model = DiscreteGust(amplitude_range=5.0, onset_range=2.0, duration_range=1.0)
    model.reset(np.random.default_rng(1), 0.01)
    # Near each end v ~ V_m pi^2 (eps / T)^2: the slope tends to zero, no kink.
    for eps in (1e-3, 1e-4):
        for t in (2.0 + eps, 3.0 - eps):
            speed = np.linalg.norm(model.sample(t, POINTS[:1]))
            np.testing.assert_allclose(speed, 5.0 * math.pi**2 * eps**2, rtol=1e-5)


def test_gust_random_draws_within_ranges():
    model = DiscreteGust(n_gusts=3)
    for seed in range(50):
        model.reset(np.random.default_rng(seed), 0.01)
        assert model.amplitudes.shape == (3,)
        assert np.all((model.amplitudes >= 3.0) & (model.amplitudes <= 6.0))
        assert np.all((model.onsets >= 2.0) & (model.onsets <= 12.0))
        assert np.all((model.durations >= 0.5) & (model.durations <= 2.0))
        assert np.all((model.headings_deg >= 0.0) & (model.headings_deg <= 360.0))
        ends = model.onsets + model.durations
        assert np.array_equal(model.sample(0.0, POINTS), np.zeros((3, 3)))
        assert np.array_equal(model.sample(float(ends.max()) + 1e-9, POINTS), np.zeros((3, 3)))
        # The wind is horizontal and the sum of the three gusts.
        t = float(model.onsets[0] + 0.5 * model.durations[0])
        wind = model.sample(t, POINTS[:1])[0]
        assert wind[2] == 0.0
        assert np.linalg.norm(wind) <= model.amplitudes.sum() + 1e-12


# --------------------------------------------------------------------------------------------
# Dryden: deterministic core
# --------------------------------------------------------------------------------------------


def test_low_altitude_model_hand_values():
    # At 1000 ft the denominator 0.177 + 0.000823 * 1000 is 1: L = 1000 ft, sigma = 0.1 W_20.
    sigmas, lengths = low_altitude_turbulence(1000 * 0.3048, 20.0)
    np.testing.assert_allclose(sigmas, [2.0, 2.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(lengths, [304.8, 304.8, 304.8], rtol=1e-12)
    # 10 m = 32.808 ft: denominator 0.204001, L_u = 32.808 / 0.204001^1.2 ft, L_w = 10 m.
    sigmas, lengths = low_altitude_turbulence(10.0, 15 * KNOT)
    h_ft = 10.0 / 0.3048
    denominator = 0.177 + 0.000823 * h_ft
    np.testing.assert_allclose(lengths, [67.366, 67.366, 10.0], rtol=1e-4)
    np.testing.assert_allclose(sigmas[2], 0.1 * 7.71667, rtol=1e-5)
    np.testing.assert_allclose(sigmas[0], 0.771667 / denominator**0.4, rtol=1e-5)
    # Below 10 ft the model is evaluated at 10 ft.
    assert np.array_equal(low_altitude_turbulence(1.0, 5.0)[1], low_altitude_turbulence(3.048, 5.0)[1])
    with pytest.raises(ValueError, match="altitude_m"):
        low_altitude_turbulence(400.0, 5.0)


def _reset_explicit(sigmas, lengths, airspeed, dt):
    model = DrydenTurbulence(sigmas, lengths, airspeed=airspeed)
    model.reset(np.random.default_rng(0), dt)
    return model


@settings(max_examples=60, deadline=None)
@given(
    sigmas=st.lists(st.floats(0.1, 5.0), min_size=3, max_size=3),
    lengths=st.lists(st.floats(0.5, 100.0), min_size=3, max_size=3),
    airspeed=st.floats(1.0, 30.0),
    dt=st.floats(1e-4, 1.0),
)
def test_exact_discretization_and_stationary_variance(sigmas, lengths, airspeed, dt):
    model = _reset_explicit(sigmas, lengths, airspeed, dt)
    # Phi_d is e^{A dt}: the Van Loan block and a direct expm agree to rounding.
    np.testing.assert_allclose(model.Phi_d, scipy.linalg.expm(model.A * dt), rtol=1e-11, atol=1e-14)
    # The Lyapunov solution gives output variance sigma^2. Its error grows like eps * tau / dt
    # (the operator I - Phi (x) Phi has eigenvalues near 2 dt / tau); tau / dt <= 1e6 here.
    variances = np.diag(model.C @ model.stationary_covariance @ model.C.T)
    np.testing.assert_allclose(variances, np.square(sigmas), rtol=1e-10)
    # The noise factor reproduces Q_d to rounding.
    G = model.noise_factor
    np.testing.assert_allclose(G @ G.T, model.Q_d, rtol=0, atol=1e-13 * np.abs(model.Q_d).max())


@pytest.mark.parametrize("dt", [0.002, 0.01, 0.5, 3.0])
def test_van_loan_noise_covariance_matches_the_integral(dt):
    # tau = (1, 0.5, 0.2) s; dt = 3 s forces the step-doubling branch (|A dt| > 1).
    model = _reset_explicit((1.0, 0.7, 0.4), (10.0, 5.0, 2.0), 10.0, dt)
    Q_c = np.pi * model.B @ model.B.T

    def integrand(s):
        E = scipy.linalg.expm(model.A * s)
        return E @ Q_c @ E.T

    integral, _ = scipy.integrate.quad_vec(integrand, 0.0, dt, epsabs=1e-13, epsrel=1e-11)
    # 1e-9: quad_vec runs at epsrel 1e-11; the doubling adds a few ulps per level.
    np.testing.assert_allclose(model.Q_d, integral, rtol=1e-9, atol=1e-12)
    Phi, Q = van_loan_discretize(model.A, Q_c, dt)
    assert np.array_equal(Phi, model.Phi_d) and np.array_equal(Q, model.Q_d)


def test_stationary_covariance_is_the_continuous_one():
    model = _reset_explicit((1.2, 0.9, 0.5), (60.0, 60.0, 10.0), 7.7, 0.002)
    continuous = scipy.linalg.solve_continuous_lyapunov(model.A, -np.pi * model.B @ model.B.T)
    # 1e-9: tau / dt is at most 3900 here, so the discrete solve loses < 4e3 eps.
    np.testing.assert_allclose(model.stationary_covariance, continuous, rtol=1e-9, atol=1e-12)


def test_exact_autocovariance_matches_dryden_correlation_functions():
    # R_u(r) = sigma_u^2 e^{-r / L_u}; R_v(r) = sigma_v^2 e^{-r / L_v} (1 - r / (2 L_v)) at
    # r = V tau; the exact discretisation reproduces them at every multiple of dt.
    sigmas, lengths, airspeed, dt = (1.5, 1.2, 0.8), (40.0, 25.0, 10.0), 5.0, 0.01
    model = _reset_explicit(sigmas, lengths, airspeed, dt)
    P = model.stationary_covariance
    for k in (1, 10, 100, 400, 2000):
        covariance = model.C @ np.linalg.matrix_power(model.Phi_d, k) @ P @ model.C.T
        r = airspeed * k * dt
        expected = [
            sigmas[0] ** 2 * math.exp(-r / lengths[0]),
            sigmas[1] ** 2 * math.exp(-r / lengths[1]) * (1 - r / (2 * lengths[1])),
            sigmas[2] ** 2 * math.exp(-r / lengths[2]) * (1 - r / (2 * lengths[2])),
        ]
        # 1e-10 absolute (sigma^2 ~ 1): rounding of Phi^k grows like k eps.
        np.testing.assert_allclose(np.diag(covariance), expected, rtol=0, atol=1e-10)
        # The axes are independent.
        off_diagonal = covariance - np.diag(np.diag(covariance))
        np.testing.assert_allclose(off_diagonal, 0.0, atol=1e-12)


def test_turbulence_axes_follow_the_mean_wind():
    model = DrydenTurbulence((2.0, 1.0, 0.5), (30.0, 30.0, 10.0), mean_wind=(3.0, 4.0, 0.0))
    model.reset(np.random.default_rng(0), 0.01)
    assert model.reference_airspeed == 5.0  # |mean_wind|
    u_axis = np.array([0.6, 0.8, 0.0])
    v_axis = np.array([-0.8, 0.6, 0.0])  # 90 degrees from u toward +j
    np.testing.assert_allclose(model.axes, np.column_stack([u_axis, v_axis, [0, 0, 1]]), atol=1e-15)
    covariance = model.output_matrix @ model.stationary_covariance @ model.output_matrix.T
    expected = model.axes @ np.diag([4.0, 1.0, 0.25]) @ model.axes.T
    # 1e-10: the stationary-variance accuracy shown above.
    np.testing.assert_allclose(covariance, expected, atol=1e-10)
    # No mean wind: u along +i and V at the floor.
    still = DrydenTurbulence((1.0, 1.0, 1.0), (5.0, 5.0, 5.0), min_airspeed=2.0)
    assert np.array_equal(still.axes, np.eye(3)) and still.reference_airspeed == 2.0


# --------------------------------------------------------------------------------------------
# Dryden: statistics of the samples
# --------------------------------------------------------------------------------------------

# tau = L / V = (0.05, 0.04, 0.03) s, so 400 s holds thousands of correlation times.
STAT_SIGMAS = np.array([1.0, 0.7, 0.5])
STAT_LENGTHS = np.array([1.0, 0.8, 0.6])
STAT_AIRSPEED = 20.0
STAT_DURATION = 400.0  # s


@pytest.mark.parametrize("dt", [0.002, 0.01])
def test_dryden_sample_statistics(dt):
    model = DrydenTurbulence(STAT_SIGMAS, STAT_LENGTHS, airspeed=STAT_AIRSPEED)
    steps = round(STAT_DURATION / dt)
    wind = run(model, seed=2024, dt=dt, steps=steps, positions=POINTS[:1])[:, 0, :]

    # Std: for a process with correlation rho, var(sample var) ~ (2 sigma^4 / T) int rho^2 ds
    # (two-sided). For u, int rho^2 = tau_u, so the relative error of the std is
    # sqrt(tau / (2 T)) = 0.79 %; v and w (int rho^2 = 5 tau / 8, shorter tau) are smaller.
    # Four standard errors: 3.2 %.
    tau_u = STAT_LENGTHS[0] / STAT_AIRSPEED
    std_tolerance = 4.0 * math.sqrt(tau_u / (2.0 * STAT_DURATION))
    ratios = wind.std(axis=0) / STAT_SIGMAS
    np.testing.assert_allclose(ratios, 1.0, atol=std_tolerance)
    # Mean: zero within 4 standard errors, sigma sqrt(2 tau / T) for an exponential correlation.
    np.testing.assert_allclose(wind.mean(axis=0), 0.0, atol=4.0 * math.sqrt(2 * tau_u / STAT_DURATION))

    # Autocorrelation of u: exp(-V s / L_u). Bartlett's formula bounds the standard error of the
    # sample autocorrelation of an exponentially correlated process by sqrt(tau / T) = 1.1 %;
    # four standard errors: 0.045.
    u = wind[:, 0] - wind[:, 0].mean()
    for lag_s in (0.5 * tau_u, tau_u, 2.0 * tau_u):
        lag = round(lag_s / dt)
        sample_rho = np.dot(u[:-lag], u[lag:]) / np.dot(u, u)
        rho = math.exp(-STAT_AIRSPEED * lag * dt / STAT_LENGTHS[0])
        assert abs(sample_rho - rho) < 4.0 * math.sqrt(tau_u / STAT_DURATION)


# --------------------------------------------------------------------------------------------
# Determinism, presets, factory, validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(WIND_PRESETS))
def test_presets_construct_sample_and_round_trip(name):
    model = make_wind(name)
    assert isinstance(model, WindModel)
    samples = run(model, seed=5, dt=0.01, steps=200)
    assert samples.shape == (200, 3, 3) and np.all(np.isfinite(samples))
    # Same seed, same wind, bit for bit; the record is JSON and rebuilds the same model.
    assert np.array_equal(samples, run(make_wind(name), seed=5, dt=0.01, steps=200))
    record = json.loads(json.dumps(model.to_dict()))
    assert np.array_equal(samples, run(make_wind(record), seed=5, dt=0.01, steps=200))


@pytest.mark.parametrize("name", ["random_constant", "gusts", "dryden_light", "paper_plus_dryden"])
def test_stochastic_presets_differ_across_seeds(name):
    model = make_wind(name)
    if name == "gusts":  # compare the drawn gusts: the wind is zero before the onset
        model.reset(np.random.default_rng(1), 0.01)
        first = (model.amplitudes.copy(), model.onsets.copy(), model.headings_deg.copy())
        model.reset(np.random.default_rng(2), 0.01)
        second = (model.amplitudes, model.onsets, model.headings_deg)
        assert all(not np.array_equal(a, b) for a, b in zip(first, second, strict=True))
        return
    assert not np.array_equal(run(model, 1, 0.01, 50), run(model, 2, 0.01, 50))


def test_global_numpy_random_is_untouched():
    # The legacy global generator is used here on purpose: the models must not draw from it.
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()  # noqa: NPY002
    for name in WIND_PRESETS:
        run(make_wind(name), seed=0, dt=0.01, steps=20)
    after = np.random.get_state()  # noqa: NPY002
    assert np.array_equal(after[1], before[1]) and after[2:] == before[2:]


def test_turbulence_depends_only_on_the_rng_state_at_reset():
    # Draws from the same generator during the episode do not change the turbulence.
    model = make_wind("dryden_moderate")
    reference = run(model, seed=9, dt=0.01, steps=30)
    rng = np.random.default_rng(9)
    model.reset(rng, 0.01)
    interleaved = []
    for k in range(30):
        rng.standard_normal(4)
        interleaved.append(model.sample(k * 0.01, POINTS))
    assert np.array_equal(reference, np.array(interleaved))


def test_preset_values():
    light = make_wind("dryden_light")
    # MIL-F-8785C light turbulence: W_20 = 15 kt = 7.717 m/s; sigma_w = 0.1 W_20; L_w = h = 10 m.
    np.testing.assert_allclose(light.sigmas[2], 0.77167, rtol=1e-4)
    np.testing.assert_allclose(light.scale_lengths[2], 10.0, rtol=1e-12)
    assert make_wind("dryden_moderate").sigmas[2] == pytest.approx(2 * light.sigmas[2])
    assert np.array_equal(make_wind("paper").velocity, [2.0, 1.0, 0.0])
    assert np.array_equal(make_wind("none").velocity, [0.0, 0.0, 0.0])


def test_make_wind_forms():
    model = ConstantWind()
    copied = make_wind(model)  # a copy: its episode state is never shared (test_vector_env.py)
    assert copied is not model and copied.to_dict() == model.to_dict()
    total = make_wind({"type": "sum", "components": ["paper", {"type": "constant", "velocity": [1, 0, 0]}]})
    assert np.array_equal(run(total, 0, 0.01, 1)[0, 0], [3.0, 1.0, 0.0])
    dryden = make_wind({"type": "dryden", "altitude_m": 10, "wind_speed_20ft": 5.0})
    assert dryden.reference_airspeed == 1.0  # no mean wind, no airspeed: the floor


def test_unknown_names_and_types_list_the_choices():
    with pytest.raises(ValueError, match="dryden_light.*paper"):
        make_wind("hurricane")
    with pytest.raises(ValueError, match="available types.*dryden"):
        make_wind({"type": "tornado"})
    with pytest.raises(ValueError, match="wind type 'constant'"):
        make_wind({"type": "constant", "speed": 3.0})
    with pytest.raises(ValueError, match="spec"):
        make_wind(3.0)


@pytest.mark.parametrize(
    ("build", "argument"),
    [
        (lambda: ConstantWind((1.0, np.nan, 0.0)), "velocity"),
        (lambda: ConstantWind((1.0, 2.0)), "velocity"),
        (lambda: RandomConstantWind(speed_range=(-1.0, 2.0)), "speed_range"),
        (lambda: RandomConstantWind(speed_range=(3.0, 2.0)), "speed_range"),
        (lambda: RandomConstantWind(direction_range_deg=(0.0, np.inf)), "direction_range_deg"),
        (lambda: RandomConstantWind(vertical_range=(0.0, 1.0, 2.0)), "vertical_range"),
        (lambda: DiscreteGust(amplitude_range=(-1.0, 2.0)), "amplitude_range"),
        (lambda: DiscreteGust(onset_range=(-1.0, 2.0)), "onset_range"),
        (lambda: DiscreteGust(duration_range=(0.0, 1.0)), "duration_range"),
        (lambda: DiscreteGust(n_gusts=0), "n_gusts"),
        (lambda: DiscreteGust(n_gusts=1.5), "n_gusts"),
        (lambda: DrydenTurbulence((1.0, 1.0, -1.0), (1.0, 1.0, 1.0)), "sigmas"),
        (lambda: DrydenTurbulence((1.0, 1.0, 1.0), (1.0, 0.0, 1.0)), "scale_lengths"),
        (lambda: DrydenTurbulence((1.0, 1.0, 1.0), None), "scale_lengths"),
        (lambda: DrydenTurbulence(), "sigmas"),
        (lambda: DrydenTurbulence(altitude_m=10.0), "wind_speed_20ft"),
        (lambda: DrydenTurbulence(altitude_m=-1.0, wind_speed_20ft=5.0), "altitude_m"),
        (lambda: DrydenTurbulence(altitude_m=10.0, wind_speed_20ft=np.nan), "wind_speed_20ft"),
        (lambda: DrydenTurbulence(altitude_m=10.0, wind_speed_20ft=5.0, airspeed=-2.0), "airspeed"),
        (
            lambda: DrydenTurbulence(altitude_m=10.0, wind_speed_20ft=5.0, min_airspeed=0.0),
            "min_airspeed",
        ),
        (
            lambda: DrydenTurbulence(altitude_m=10, wind_speed_20ft=5, mean_wind=(0, 0, np.inf)),
            "mean_wind",
        ),
        (lambda: SumWind(), "models"),
        (lambda: SumWind(ConstantWind(), "paper"), "models"),
    ],
)
def test_invalid_arguments_raise_naming_the_argument(build, argument):
    with pytest.raises(ValueError, match=argument):
        build()


def test_invalid_reset_and_sample_calls():
    model = make_wind("dryden_light")
    with pytest.raises(RuntimeError, match="reset"):
        model.sample(0.0, POINTS)
    for bad_dt in (0.0, -0.01, np.nan):
        with pytest.raises(ValueError, match="dt"):
            model.reset(np.random.default_rng(0), bad_dt)
    model.reset(np.random.default_rng(0), 0.01)
    with pytest.raises(ValueError, match="positions"):
        model.sample(0.0, np.zeros(3))
    model.sample(0.0, POINTS)
    # Each call advances the turbulence by dt: a repeated or skipped time is an error.
    with pytest.raises(ValueError, match="next step time"):
        model.sample(0.0, POINTS)
    with pytest.raises(ValueError, match="next step time"):
        model.sample(0.02, POINTS)
    with pytest.raises(RuntimeError, match="reset"):
        RandomConstantWind().sample(0.0, POINTS)


@pytest.mark.parametrize("length", [5e-324, 1e-300, 0.0099])
def test_dryden_rejects_scale_lengths_too_short_to_discretize(length):
    """Found by hypothesis: a subnormal L gave V / L = inf and an OverflowError in the discretization."""
    from uav_payload_env.wind.models import MIN_SCALE_LENGTH, make_wind

    with pytest.raises(ValueError, match="scale_lengths"):
        make_wind({"type": "dryden", "sigmas": [1.0] * 3, "scale_lengths": [length] * 3, "airspeed": 5.0})
    wind = make_wind({"type": "dryden", "sigmas": [1.0] * 3, "scale_lengths": [MIN_SCALE_LENGTH] * 3, "airspeed": 5.0})
    wind.reset(np.random.default_rng(0), 0.002)
    assert np.all(np.isfinite([wind.sample(k * 0.002, np.zeros((2, 3))) for k in range(100)]))


_BATCH_SPECS = [
    "paper",
    "random_constant",
    {"type": "discrete_gust", "n_gusts": 3, "onset_range": [0.0, 0.05], "duration_range": [0.02, 0.1]},
    "paper_plus_dryden",
    {"type": "sum", "components": ["random_constant", {"type": "sum", "components": ["gusts", "dryden_light"]}]},
]


@pytest.mark.parametrize("spec", _BATCH_SPECS, ids=lambda s: s if isinstance(s, str) else s["type"])
def test_batched_sampler_gives_the_bits_of_each_models_sample(spec):
    """Three environments, blocks of 5 steps from different first steps: the batch equals each
    model's own sample call by call, to the bit (the vector env relies on it)."""
    from uav_payload_env.wind.batched import BatchedWindSampler

    dt, n_envs, block = 0.002, 3, 5
    batched = [make_wind(spec) for _ in range(n_envs)]
    own = [make_wind(spec) for _ in range(n_envs)]
    sampler = BatchedWindSampler(batched)
    points = np.zeros((2, 3))
    for i in range(n_envs):
        batched[i].reset(np.random.default_rng(i), dt)
        own[i].reset(np.random.default_rng(i), dt)
        sampler.refresh(i, batched[i])
    assert sampler._batched.all()  # every row on the batched path, none through model.sample
    steps = np.zeros(n_envs, dtype=np.int64)
    for rows in ([0, 1, 2], [1], [0, 2], [0, 1, 2]):
        rows = np.array(rows)
        winds = sampler.sample(rows, steps[rows], block, dt, lambda i: points)
        for k, i in enumerate(rows):
            expected = [own[i].sample((steps[i] + s) * dt, points)[0] for s in range(block)]
            assert winds[k].tobytes() == np.array(expected).tobytes()
        steps[rows] += block


def test_batched_sampler_falls_back_to_model_sample_for_another_structure():
    """A reset option may give one environment a wind the batch cannot hold (another type, or a
    Dryden filter of another spec): that row is sampled through the model's own method."""
    from uav_payload_env.wind.batched import BatchedWindSampler

    dt = 0.002
    models = [make_wind("dryden_light") for _ in range(2)]
    sampler = BatchedWindSampler(models)
    other = make_wind("dryden_moderate")
    twin = make_wind("dryden_moderate")
    models[0].reset(np.random.default_rng(0), dt)
    sampler.refresh(0, models[0])
    for model in (other, twin):
        model.reset(np.random.default_rng(1), dt)
    sampler.refresh(1, other)
    assert sampler._batched.tolist() == [True, False]
    winds = sampler.sample(np.array([1]), np.array([0]), 4, dt, lambda i: np.zeros((2, 3)))
    expected = [twin.sample(s * dt, np.zeros((2, 3)))[0] for s in range(4)]
    assert winds[0].tobytes() == np.array(expected).tobytes()


@pytest.mark.parametrize("ctrl_dt", [0.01, 0.9])  # 5 substeps, and 450
def test_dryden_rows_of_the_vector_env_are_the_single_models_over_long_blocks(ctrl_dt):
    """The batched Dryden filter over 5 and 450 substeps per step: the single model's winds and states."""
    import gymnasium as gym

    import uav_payload_env  # noqa: F401

    kwargs = {"ctrl_dt": ctrl_dt, "max_episode_steps": 12 if ctrl_dt > 0.1 else 150}
    venv = gym.make_vec("UAVPayloadTurbulence-v0", num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    venv.reset(seed=11)
    hover = np.tile(venv.unwrapped.hover_action, (2, 1)).astype(np.float32)
    single = gym.make("UAVPayloadTurbulence-v0", **kwargs)
    single.reset(seed=12)
    for _ in range(kwargs["max_episode_steps"] - 1):
        _, _, term, _, infos = venv.step(hover)
        _, _, s_term, _, s_info = single.step(hover[1])
        np.testing.assert_array_equal(infos["wind"][1], s_info["wind"])
        np.testing.assert_array_equal(infos["state"][1], s_info["state"])
        if term[1] or s_term:
            break


def test_dryden_batch_noise_blocks_across_refills_reloads_and_growth():
    """The batch draws each row's noise a block at a time: over blocks of 7 steps that
    cross the refills at odd places, a row reloaded with a new episode's model halfway, and one
    call longer than the block (which grows it), every row equals its own model's sample calls."""
    from uav_payload_env.wind.batched import BatchedWindSampler

    dt, n_envs = 0.002, 3
    batched = [make_wind("dryden_light") for _ in range(n_envs)]
    own = [make_wind("dryden_light") for _ in range(n_envs)]
    sampler = BatchedWindSampler(batched)
    points = np.zeros((2, 3))
    for i in range(n_envs):
        batched[i].reset(np.random.default_rng(i), dt)
        own[i].reset(np.random.default_rng(i), dt)
        sampler.refresh(i, batched[i])
    block = sampler._batch.noise.shape[1]
    steps = np.zeros(n_envs, dtype=np.int64)
    lengths = [7] * (2 * block // 7 + 3) + [block + 13, 7, 7]
    for call, n in enumerate(lengths):
        if call == len(lengths) // 2:  # row 1 starts a new episode
            batched[1] = make_wind("dryden_light")
            own[1] = make_wind("dryden_light")
            batched[1].reset(np.random.default_rng(99), dt)
            own[1].reset(np.random.default_rng(99), dt)
            sampler.refresh(1, batched[1])
            steps[1] = 0
        rows = np.arange(n_envs) if call % 3 else np.array([0, 2])
        winds = sampler.sample(rows, steps[rows], n, dt, lambda i: points)
        for k, i in enumerate(rows):
            expected = [own[i].sample((steps[i] + s) * dt, points)[0] for s in range(n)]
            assert winds[k].tobytes() == np.array(expected).tobytes(), (call, i)
        steps[rows] += n
    assert sampler._batch.noise.shape[1] == block + 13  # grown once


def test_dryden_step_updates_a_strided_state_in_place():
    """`dryden_step` is the one implementation (single model and batch): any array layout works."""
    from uav_payload_env.wind.models import dryden_step

    model = make_wind("dryden_light")
    model.reset(np.random.default_rng(0), 0.002)
    columns = np.tile(model.state, (3, 1)).T.copy()  # column 0 is a strided copy of the state
    xi = np.random.default_rng(1).standard_normal(5)
    wind_strided, wind_plain = np.empty(3), np.empty(3)
    plain = model.state.copy()
    args = (model.Phi_d, model.noise_factor, model.output_matrix, model.mean_wind, xi)
    dryden_step(columns[:, 0], *args, wind_strided)
    dryden_step(plain, *args, wind_plain)
    assert columns[:, 0].tobytes() == plain.tobytes() and wind_strided.tobytes() == wind_plain.tobytes()
