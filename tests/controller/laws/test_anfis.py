"""ANFIS core: structure, least squares, analytic gradients, MATLAB's step-size rule, hybrid learning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.controller.laws import anfis as A


def _random_model(rng: np.random.Generator, n: int = 4) -> A.AnfisModel:
    premise = np.empty((2, n, 3))
    premise[:, :, 0] = rng.uniform(0.2, 0.8, (2, n))
    premise[:, :, 1] = rng.uniform(0.8, 3.0, (2, n))
    premise[:, :, 2] = np.sort(rng.uniform(-1.0, 1.0, (2, n)), axis=1)
    return A.AnfisModel(premise, rng.normal(size=(n * n, 3)))


def _sse(model: A.AnfisModel, x: np.ndarray, y: np.ndarray) -> float:
    e = y - A.evaluate(model, x)
    return float(e @ e)


# ------------------------------------------------------------------------------------ structure


def test_grid_premise_is_matlab_genfis():
    x = np.array([[-0.3, 2.0], [0.9, -4.0], [0.1, 0.0]])
    p = A.grid_premise(x, 4)
    np.testing.assert_allclose(p[0, :, 0], 1.2 / 6.0)
    np.testing.assert_allclose(p[1, :, 0], 6.0 / 6.0)
    np.testing.assert_array_equal(p[:, :, 1], 2.0)
    np.testing.assert_allclose(p[0, :, 2], [-0.3, 0.1, 0.5, 0.9])
    np.testing.assert_allclose(p[1, :, 2], [-4.0, -2.0, 0.0, 2.0])


def test_gbell_values():
    # μ(c) = 1, μ(c ± a) = ½ for every b, and the slope at the crossover is −b/(2a).
    a, b, c = 0.5, 3.0, 0.2
    assert A.gbell(c, a, b, c) == 1.0
    assert A.gbell(c + a, a, b, c) == pytest.approx(0.5)
    assert A.gbell(c - a, a, b, c) == pytest.approx(0.5)
    mu, _, _, dc = A.gbell_partials(c + a, a, b, c)
    assert dc == pytest.approx(b / (2 * a))  # ∂μ/∂c = −∂μ/∂x


def test_regressor_row_matches_rule_by_rule_construction():
    rng = np.random.default_rng(3)
    m = _random_model(rng)
    x = rng.uniform(-1, 1, (7, 2))
    a = A.regressor(m.premise, x)
    assert a.shape == (7, 48)
    for s in range(7):
        w = [A.gbell(x[s, 0], *m.premise[0, i]) * A.gbell(x[s, 1], *m.premise[1, j]) for i in range(4) for j in range(4)]
        wn = np.array(w) / sum(w)
        row = np.ravel([[wk * x[s, 0], wk * x[s, 1], wk] for wk in wn])
        np.testing.assert_allclose(a[s], row, rtol=1e-12, atol=1e-15)
    # Σ w̄ = 1 on every row, so the output equals A·θ.
    np.testing.assert_allclose(a[:, 2::3].sum(axis=1), 1.0)
    np.testing.assert_allclose(A.evaluate(m, x), a @ m.consequent.ravel())


# ---------------------------------------------------------------------------------- forward pass


def test_lse_equals_lstsq_and_is_optimal():
    rng = np.random.default_rng(4)
    m = _random_model(rng)
    x = rng.uniform(-1, 1, (300, 2))
    y = np.sin(3 * x[:, 0]) + x[:, 1] ** 3
    theta = A.lse_consequent(m.premise, x, y)
    reg = A.regressor(m.premise, x)
    ref, *_ = np.linalg.lstsq(reg, y, rcond=None)
    np.testing.assert_allclose(theta.ravel(), ref, rtol=1e-9, atol=1e-9)
    # Normal equations: the residual is orthogonal to every regressor column.
    resid = y - reg @ theta.ravel()
    assert np.max(np.abs(reg.T @ resid)) < 1e-9 * np.linalg.norm(y) * len(y)


def test_linear_target_is_reproduced_exactly():
    # A first-order Sugeno system contains every affine map (all rules equal), so LSE finds it.
    rng = np.random.default_rng(5)
    x = rng.uniform(-2, 3, (200, 2))
    y = 2.0 * x[:, 0] - 3.0 * x[:, 1] + 1.0
    res = A.train(x, y, epochs=1)
    assert res.train_rmse[0] < 1e-10
    np.testing.assert_allclose(res.best_train([0.7, -1.1]), [2.0 * 0.7 + 3.3 + 1.0], atol=1e-9)


# --------------------------------------------------------------------------------- backward pass


def test_gbell_partials_match_finite_differences():
    a, b, c, h = 0.4, 1.7, -0.1, 1e-7
    for x in (-0.9, -0.3, 0.05, 0.3, 1.2):
        mu, da, db, dc = A.gbell_partials(x, a, b, c)
        assert da == pytest.approx((A.gbell(x, a + h, b, c) - A.gbell(x, a - h, b, c)) / (2 * h), rel=1e-6)
        assert db == pytest.approx((A.gbell(x, a, b + h, c) - A.gbell(x, a, b - h, c)) / (2 * h), rel=1e-6)
        assert dc == pytest.approx((A.gbell(x, a, b, c + h) - A.gbell(x, a, b, c - h)) / (2 * h), rel=1e-6)
    _, da, db, dc = A.gbell_partials(c, a, b, c)  # at the centre μ is flat in b and c
    assert (da, db, dc) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_premise_gradient_matches_finite_differences_for_every_parameter(seed):
    rng = np.random.default_rng(seed)
    m = _random_model(rng)
    x = rng.uniform(-1.2, 1.2, (150, 2))
    y = np.cos(2 * x[:, 0]) * x[:, 1]
    grad, sse = A.premise_gradient(m, x, y)
    assert sse == pytest.approx(_sse(m, x, y), rel=1e-12)
    h = 1e-6
    for idx in np.ndindex(m.premise.shape):  # all 24 parameters (a, b, c of 8 MFs)
        pp, pm = m.premise.copy(), m.premise.copy()
        pp[idx] += h
        pm[idx] -= h
        fd = (_sse(A.AnfisModel(pp, m.consequent), x, y) - _sse(A.AnfisModel(pm, m.consequent), x, y)) / (2 * h)
        assert grad[idx] == pytest.approx(fd, rel=1e-5, abs=1e-7 * np.max(np.abs(grad))), idx


def test_premise_step_has_fixed_length_along_negative_gradient():
    rng = np.random.default_rng(6)
    m = _random_model(rng)
    x = rng.uniform(-1, 1, (100, 2))
    y = x[:, 0] ** 2 - x[:, 1]
    grad, _ = A.premise_gradient(m, x, y)
    new = A.premise_step(m.premise, grad, 0.01, np.full(2, 1e-9))
    delta = new - m.premise
    assert np.linalg.norm(delta) == pytest.approx(0.01, rel=1e-9)
    np.testing.assert_allclose(delta, -0.01 * grad / np.linalg.norm(grad), rtol=0, atol=1e-15)
    # A small enough step along −g lowers the error (with consequents held).
    assert _sse(A.AnfisModel(new, m.consequent), x, y) < _sse(m, x, y)
    assert np.array_equal(A.premise_step(m.premise, np.zeros_like(grad), 0.01, np.full(2, 1e-9)), m.premise)


def test_premise_step_keeps_width_and_slope_positive():
    p = np.array([[[1e-3, 0.02, 0.0]] * 2] * 2)
    g = np.zeros_like(p)
    g[:, :, 0] = 1.0
    g[:, :, 1] = 1.0
    new = A.premise_step(p, g, 1.0, np.array([1e-4, 2e-4]))
    np.testing.assert_array_equal(new[0, :, 0], 1e-4)
    np.testing.assert_array_equal(new[1, :, 0], 2e-4)
    np.testing.assert_array_equal(new[:, :, 1], A.B_MIN)


# ----------------------------------------------------------------------------------- step size


def _run_rule(errors, step=0.01):
    """Apply the rule after every epoch as anfisLearning does; return the step size after each epoch."""
    e = np.asarray(errors, dtype=float)
    last_dec = last_inc = 0
    out = []
    for i in range(len(e)):
        step, last_dec, last_inc = A.update_step_size(e, i, step, last_dec, last_inc, 0.9, 1.1)
        out.append(step)
    return np.array(out)


def test_step_size_grows_after_four_straight_decreases_then_waits_four_epochs():
    steps = _run_rule([10, 9, 8, 7, 6, 5, 4, 3, 2, 1])
    # epochs are 1-based in MATLAB's messages: "increases to 0.011 after epoch 5", again after 9.
    np.testing.assert_allclose(steps, [0.01] * 4 + [0.011] * 4 + [0.0121] * 2)


def test_step_size_shrinks_after_two_up_down_swings():
    # up, down, up, down (e0 < e1 > e2 < e3 > e4): two "increase then decrease" → ×0.9 after epoch 5.
    steps = _run_rule([4.0, 4.5, 3.9, 4.2, 3.8, 4.1, 3.7, 4.0, 3.6, 3.9])
    assert steps[3] == 0.01
    assert steps[4] == pytest.approx(0.009)
    # The zig-zag continues, but the next decrease waits four epochs (after epoch 9).
    np.testing.assert_allclose(steps[5:8], 0.009)
    assert steps[8] == pytest.approx(0.0081)


def test_step_size_unchanged_on_monotone_rise_or_plateau():
    np.testing.assert_array_equal(_run_rule([1, 2, 3, 4, 5, 6, 7]), 0.01)
    np.testing.assert_array_equal(_run_rule([1, 1, 1, 1, 1, 1]), 0.01)
    # Three decreases then a rise is not four in a row.
    np.testing.assert_array_equal(_run_rule([4, 3, 2, 1, 1.5, 1.2]), 0.01)


# ------------------------------------------------------------------------------- hybrid learning


def _f2(x):
    return np.sin(2 * x[:, 0]) * np.cos(1.5 * x[:, 1]) + 0.5 * x[:, 1] ** 2


def test_fits_smooth_nonlinear_function():
    # sin(2x)·cos(1.5y) + y²/2 on [−1, 1]², 1000 random samples split alternately, 50 epochs.
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (1000, 2))
    xt, yt, xc, yc = A.split_half(x, _f2(x))
    res = A.train(xt, yt, xc, yc, epochs=50)
    assert res.train_rmse[-1] < 0.003  # output spans ≈ 2.3: 0.13 %
    assert res.check_rmse[-1] < 0.003
    assert res.train_rmse[-1] < res.train_rmse[0] / 5  # the premise learning matters
    x_new = rng.uniform(-1, 1, (500, 2))
    assert A.rmse(res.best_check, x_new, _f2(x_new)) < 0.004


def test_fits_saturating_product_in_two_epochs():
    # tanh(2x)·y on [−2, 2]² (output in [−2, 2]): the paper's 2 epochs.
    rng = np.random.default_rng(2)
    x = rng.uniform(-2, 2, (1000, 2))
    y = np.tanh(2 * x[:, 0]) * x[:, 1]
    xt, yt, xc, yc = A.split_half(x, y)
    res = A.train(xt, yt, xc, yc, epochs=2)
    assert len(res.train_rmse) == 2 and len(res.check_rmse) == 2
    assert res.train_rmse.max() < 0.03
    assert res.check_rmse.max() < 0.035


def test_training_bookkeeping_is_consistent():
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, (400, 2))
    xt, yt, xc, yc = A.split_half(x, _f2(x) + 0.05 * rng.normal(size=400), mode="halves")
    res = A.train(xt, yt, xc, yc, epochs=12, step_size=0.05)
    assert res.best_train_epoch == int(np.argmin(res.train_rmse)) + 1
    assert res.best_check_epoch == int(np.argmin(res.check_rmse)) + 1
    assert A.rmse(res.best_train, xt, yt) == pytest.approx(res.train_rmse.min(), rel=1e-10)
    assert A.rmse(res.best_check, xc, yc) == pytest.approx(res.check_rmse.min(), rel=1e-10)
    assert A.rmse(res.initial, xt, yt) == pytest.approx(res.train_rmse[0], rel=1e-10)
    # Epoch 1 starts from the grid partition with its LSE consequents.
    np.testing.assert_array_equal(res.initial.premise, A.grid_premise(xt))
    assert res.step_sizes[0] == 0.05
    # Without checking data only the training system comes back.
    alone = A.train(xt, yt, epochs=3)
    assert alone.best_check is None and alone.check_rmse.size == 0


def test_first_premise_move_has_the_initial_step_length():
    rng = np.random.default_rng(8)
    x = rng.uniform(-1, 1, (300, 2))
    res = A.train(x, _f2(x), epochs=2)
    assert res.best_train_epoch == 2
    assert np.linalg.norm(res.best_train.premise - res.initial.premise) == pytest.approx(0.01, rel=1e-9)


def test_error_goal_stops_training():
    rng = np.random.default_rng(9)
    x = rng.uniform(-1, 1, (50, 2))
    res = A.train(x, 3 * x[:, 0] - x[:, 1], epochs=20, error_goal=1e-8)
    assert len(res.train_rmse) == 1


def test_split_half_modes():
    x = np.arange(10.0).reshape(5, 2)
    y = np.arange(5.0)
    xt, yt, xc, yc = A.split_half(x, y)
    np.testing.assert_array_equal(yt, [0, 2, 4])
    np.testing.assert_array_equal(yc, [1, 3])
    xt, yt, xc, yc = A.split_half(x, y, mode="halves")
    np.testing.assert_array_equal(yt, [0, 1, 2])
    np.testing.assert_array_equal(yc, [3, 4])
    with pytest.raises(ValueError, match="split mode"):
        A.split_half(x, y, mode="random")


# ------------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "x, y, match",
    [
        (np.empty((0, 2)), np.empty(0), "x_train is empty"),
        (np.ones((5, 3)), np.ones(5), r"x_train must have shape \(N, 2\)"),
        (np.ones((5, 2)), np.ones(4), "y_train must be a vector of 5"),
        (np.array([[0.0, 1.0], [np.nan, 0.0]]), np.ones(2), "x_train has a non-finite value .*row 1"),
        (np.ones((3, 2)), np.array([1.0, np.inf, 0.0]), "y_train has a non-finite value .*index 1"),
    ],
)
def test_bad_training_data_raises_naming_the_field(x, y, match):
    with pytest.raises(ValueError, match=match):
        A.train(x, y)


def test_bad_settings_raise():
    x = np.random.default_rng(0).uniform(size=(20, 2))
    y = x.sum(axis=1)
    with pytest.raises(ValueError, match="epochs"):
        A.train(x, y, epochs=0)
    with pytest.raises(ValueError, match="step_size"):
        A.train(x, y, step_size=math.nan)
    with pytest.raises(ValueError, match="n_mf"):
        A.train(x, y, n_mf=1)
    with pytest.raises(ValueError, match="x_check and y_check"):
        A.train(x, y, x_check=x)
    with pytest.raises(ValueError, match="x must have shape"):
        A.evaluate(A.train(x, y, epochs=1).best_train, np.ones((2, 2, 2)))


def test_model_rejects_bad_parameters():
    good = np.tile([0.5, 2.0, 0.0], (2, 4, 1))
    with pytest.raises(ValueError, match=r"premise must have shape \(2, n, 3\)"):
        A.AnfisModel(np.ones((3, 4, 3)), np.ones((16, 3)))
    with pytest.raises(ValueError, match=r"consequent must have shape \(16, 3\)"):
        A.AnfisModel(good, np.ones((15, 3)))
    bad = good.copy()
    bad[0, 1, 0] = 0.0
    with pytest.raises(ValueError, match="width a and slope b must be > 0"):
        A.AnfisModel(bad, np.ones((16, 3)))
    bad = good.copy()
    bad[1, 2, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        A.AnfisModel(bad, np.ones((16, 3)))
