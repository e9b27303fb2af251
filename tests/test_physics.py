"""Physics against closed forms and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from tolerances import LINALG_RTOL

from maglev_gym.linear import linear_model, published_matrices
from maglev_gym.params import EMSParams, ParameterError
from maglev_gym.physics import (
    derivatives,
    equilibrium_current,
    equilibrium_state,
    flux_density,
    magnet_force,
    numerical_linearisation,
    rk4_step,
    transition,
)

P = EMSParams()


def test_published_matrices_by_hand():
    # docs/model.md §4 with the §2 numbers written out independently.
    d = 0.1 + (1.0 / 10.0) * 2000 * 0.01  # L + K_i N A = 2.1 H
    kg, kb, ki = 1.0 / 0.015, 2 * 9810 / 1.0, 1.0 / 10.0
    A_ref = np.array(
        [[-10 / d, -kg * 2000 * 0.01 / d, 0], [kb * ki / 1000, 0, -kb * kg / 1000], [0, -1, 0]]
    )
    m = published_matrices(P)
    np.testing.assert_allclose(m.A, A_ref, rtol=1e-12)
    np.testing.assert_allclose(m.B_u.ravel(), [1 / d, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(m.B_zt.ravel(), [kg * 2000 * 0.01 / d, 0, 1], rtol=1e-12)
    np.testing.assert_allclose(m.C, [[1, 0, 0], [ki, 0, -kg], [0, 0, 1]], rtol=1e-12)


def test_linearisation_of_nonlinear_model_equals_published():
    A, B_u, B_zt = numerical_linearisation(P)
    m = published_matrices(P)
    np.testing.assert_allclose(A, m.A, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(B_u, m.B_u, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(B_zt, m.B_zt, rtol=1e-8, atol=1e-12)
    # Output map: b = K_i i - K_g (z_t - z) is the flux law's gradient.
    eps = 1e-6
    db_di = (flux_density(10 + eps, 0.015, P) - flux_density(10 - eps, 0.015, P)) / (2 * eps)
    db_dg = (flux_density(10, 0.015 + eps * 1e-3, P) - flux_density(10, 0.015 - eps * 1e-3, P)) / (
        2 * eps * 1e-3
    )
    np.testing.assert_allclose([db_di[0], db_dg[0]], m.C[1, [0, 2]], rtol=1e-7)


def test_equilibrium_holds():
    x0 = equilibrium_state(P)
    np.testing.assert_allclose(x0, [10.0, 0.0, 0.015])
    np.testing.assert_allclose(derivatives(x0, P.u_o, 0.0, P)[0], 0.0, atol=1e-12)
    assert magnet_force(10.0, 0.015, P)[0] == pytest.approx(P.mass * P.g)
    # A payload needs more current: F ~ I^2 -> I = I_o sqrt(m'/m).
    heavy = P.replace(payload=250.0)
    assert equilibrium_current(heavy) == pytest.approx(10 * math.sqrt(1.25), rel=1e-12)
    xh = equilibrium_state(heavy)
    np.testing.assert_allclose(derivatives(xh, heavy.R_eff * xh[0], 0, heavy)[0], 0, atol=1e-10)


def test_open_loop_has_exactly_one_unstable_pole():
    poles = np.linalg.eigvals(published_matrices(P).A)
    assert np.sum(poles.real > 0) == 1
    unstable = poles[poles.real > 0][0]
    assert abs(unstable.imag) < LINALG_RTOL * abs(unstable)
    sys = linear_model(P)
    np.testing.assert_allclose(np.sort_complex(sys.poles()), np.sort_complex(poles),
                               rtol=LINALG_RTOL)


def _rhs(u, zt, params):
    def f(_t, y):
        return derivatives(y[None, :], u, zt, params)[0]

    return f


@pytest.mark.parametrize("params", [P, P.replace(B_sat=1.3, R_factor=1.2)])
def test_rk4_agrees_with_solve_ivp(params):
    x = np.array([[10.5, 0.01, 0.0148]])
    u, zt, dt = 112.0, 0.2, 1e-3
    xs = [x[0]]
    for _ in range(200):
        x = rk4_step(x, u, zt, dt, 1, params)
        xs.append(x[0])
    sol = solve_ivp(_rhs(u, zt, params), (0, 0.2), xs[0], method="DOP853", rtol=1e-12,
                    atol=1e-14, t_eval=np.arange(201) * dt)
    err = np.abs(np.array(xs) - sol.y.T) / np.array([10.0, 1.0, 0.015])
    assert err.max() < 1e-8


def test_rk4_fourth_order_convergence():
    x0 = np.array([[11.0, 0.0, 0.0145]])
    u, zt, T = 90.0, -0.1, 0.05
    sol = solve_ivp(_rhs(u, zt, P), (0, T), x0[0], method="DOP853", rtol=1e-13, atol=1e-15)
    ref = sol.y[:, -1]
    errs = []
    for n_sub in (1, 2, 4):
        x = x0.copy()
        steps = 10
        for _ in range(steps):
            x = rk4_step(x, u, zt, T / steps, n_sub, P)
        errs.append(np.abs((x[0] - ref) / np.array([10, 1, 0.015])).max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders


def test_saturation_law():
    sat = P.replace(B_sat=1.2, sat_exponent=4.0)
    i = np.array([5.0, 10.0, 20.0, 40.0])
    b_ideal = flux_density(i, 0.015, P)
    b_sat = flux_density(i, 0.015, sat)
    np.testing.assert_allclose(b_ideal, i / 10)
    b_lin = i / 10
    np.testing.assert_allclose(b_sat, b_lin / (1 + (b_lin / 1.2) ** 4) ** 0.25, rtol=1e-12)
    assert np.all(b_sat < 1.2) and np.all(np.diff(b_sat) > 0)
    # The circuit's dB/dt uses h = dB/dB_lin: check with a finite difference of B(I(t), G(t)).
    x = np.array([[12.0, 0.0, 0.016]])
    xdot = derivatives(x, 150.0, 0.3, sat)[0]
    h = 1e-7
    b1 = flux_density(x[0, 0] + h * xdot[0], x[0, 2] + h * xdot[2], sat)[0]
    b0 = flux_density(x[0, 0] - h * xdot[0], x[0, 2] - h * xdot[2], sat)[0]
    bdot = (b1 - b0) / (2 * h)
    # Circuit equation: u = R I + L dI/dt + N A dB/dt.
    lhs = sat.R_eff * 12.0 + sat.L * xdot[0] + sat.N * sat.A * bdot
    assert lhs == pytest.approx(150.0, rel=1e-6)


def test_transition_flags_left_domain_rows():
    x = np.array([[10.0, 0.0, 0.015], [10.0, 0.0, -0.001], [10.0, 0.0, 0.0]])
    _, acc, b = transition(x, 100.0, 0.0, 1e-3, 1, P)  # gap 0 must not raise
    assert np.isfinite(acc[0]) and np.isnan(acc[1]) and np.isnan(b[1]) and np.isnan(acc[2])


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("mass", -1.0, "mass"), ("G_o", 0.0, "G_o"), ("R", float("nan"), "NaN"),
     ("u_max", float("-inf"), "u_min"), ("payload", -2000.0, "payload"), ("N", "x", "real number")],
)
def test_bad_parameters_raise(field, value, match):
    with pytest.raises(ParameterError, match=match):
        EMSParams(**{field: value})


def test_params_replace_and_round_trip():
    p = P.replace(payload=100.0)
    assert p.total_mass == 1100.0 and p.F_o == P.F_o
    assert EMSParams.from_dict(p.to_dict()) == p
    with pytest.raises(ParameterError, match="unknown EMSParams field"):
        P.replace(massx=1.0)
    assert P.K_i == 0.1 and P.K_g == pytest.approx(1 / 0.015) and P.K_b == 19620.0
    assert P.u_o == 100.0 and P.d == pytest.approx(2.1)


def test_batched_functions_do_not_mutate_inputs():
    x = np.array([[10.5, 0.01, 0.0148]])
    x_copy = x.copy()
    rk4_step(x, 112.0, 0.2, 1e-3, 2, P)
    transition(x, 112.0, 0.2, 1e-3, 1, P)
    derivatives(x, 112.0, 0.2, P)
    np.testing.assert_array_equal(x, x_copy)


def test_batch_rows_are_independent_and_match_single_rows():
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.uniform(8, 12, 5), rng.normal(0, 0.01, 5), rng.uniform(0.012,
                                                                                   0.018, 5)])
    u = rng.uniform(50, 150, 5)
    zt = rng.normal(0, 0.1, 5)
    params = np.stack([P.replace(payload=float(m)).as_array() for m in rng.uniform(0, 300, 5)])
    batch = rk4_step(x, u, zt, 1e-3, 1, params)
    for i in range(5):
        one = rk4_step(x[i : i + 1], u[i], zt[i], 1e-3, 1, params[i])
        np.testing.assert_array_equal(batch[i], one[0])


@pytest.mark.parametrize("b_sat", [math.inf, 1.2])  # the ideal magnet (SIMD) and saturation
def test_simd_batch_equals_each_row_alone_bit_for_bit(b_sat):
    """A batch long enough for the vectorised loop (37 rows: SIMD body and remainder) equals,
    bit for bit, each row stepped alone (one row: the loop's scalar remainder), with
    substeps and rows left inactive."""
    from maglev_gym.physics import param_columns, rk4_rows

    rng = np.random.default_rng(5)
    n = 37
    X = np.vstack([rng.uniform(8, 12, n), rng.normal(0, 0.01, n), rng.uniform(0.012, 0.018, n)])
    U, ZT = rng.uniform(50, 150, n), rng.normal(0, 0.1, n)
    prm = param_columns(P.replace(B_sat=b_sat), n)
    active = rng.random(n) < 0.8
    sat = bool(np.isfinite(b_sat))
    batch = X.copy()
    for _ in range(20):
        rk4_rows(sat, batch, U, ZT, prm, active, 1e-3, 3)
    for i in range(n):
        one = np.ascontiguousarray(X[:, i : i + 1])
        for _ in range(20):
            rk4_rows(sat, one, U[i : i + 1], ZT[i : i + 1], np.ascontiguousarray(prm[:, i : i + 1]),
                     active[i : i + 1], 1e-3, 3)
        assert batch[:, i].tobytes() == one[:, 0].tobytes(), i
    assert not np.array_equal(batch[:, active], X[:, active])  # the active rows did move
    np.testing.assert_array_equal(batch[:, ~active], X[:, ~active])
