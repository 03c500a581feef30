"""First-order Takagi–Sugeno ANFIS with two inputs and hybrid learning (Jang 1993; MATLAB ``anfis``).

Structure (the paper's Table 1 topology, eqs. 26–41 generalised from 2 to n² rules):

* layer 1: ``n`` generalised-bell membership functions per input,
  ``μ(x) = 1 / (1 + |(x − c)/a|^(2b))``, parameters (a, b, c) per MF;
* layer 2: grid partition, one rule per pair of MFs, firing strength ``w_k = μ1_i(x1)·μ2_j(x2)``
  with rule index ``k = i·n + j`` (input 1 varies slowest, as MATLAB's ``genfis`` lists them);
* layer 3: normalisation ``w̄_k = w_k / Σ w``;
* layer 4: linear consequents ``f_k = p_k·x1 + q_k·x2 + r_k``;
* layer 5: ``ŷ = Σ w̄_k f_k``.

With the premise fixed, ŷ is linear in the 3·n² consequents: ``ŷ = A θ`` with the regressor row
``[w̄1·x1, w̄1·x2, w̄1, …, w̄R·x1, w̄R·x2, w̄R]``. (The paper's eqs. 32–38 write this for two rules
only; eq. 41 is ``f − f̂``.)

Hybrid learning, epoch by epoch as MATLAB's ``anfis`` does it (``learning.c``, ``anfisLearning``):

1. forward pass: the consequents are the least-squares solution of ``A θ = y`` on the training
   data (MATLAB runs a recursive LSE started from P = 10⁶·I, which equals batch least squares up
   to a 10⁻⁶ ridge; here ``numpy.linalg.lstsq``, the minimum-norm solution when A is rank-deficient);
2. the epoch's training RMSE and checking RMSE are those of (current premise, new consequents);
   the pair with the lowest training RMSE and the pair with the lowest checking RMSE so far are kept;
3. backward pass: the gradient g of ``E = Σ (y − ŷ)²`` with respect to every premise parameter
   (analytic); the premise moves a fixed length ``η`` along the normalised gradient,
   ``Δ = −η·g/‖g‖`` (no move when ‖g‖ = 0);
4. the step size η is updated from the history of training errors (:func:`update_step_size`).

Training stops after ``epochs`` epochs or as soon as the minimum training RMSE is ≤ ``error_goal``
(MATLAB's ErrorGoal, default 0).

Everything here is unit-agnostic: inputs and output carry whatever units the caller uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Lower bound on an MF width ``a`` as a fraction of that input's data range (a → 0 makes the MF a spike).
A_MIN_FRACTION = 1e-6
#: Lower bound on an MF slope ``b`` (b must stay > 0 for a bell; below 0.5 the MF has a cusp at c).
B_MIN = 1e-2

SPLIT_MODES = ("alternate", "halves")


@dataclass(frozen=True)
class AnfisModel:
    """A trained (or initial) two-input first-order Sugeno system with a grid rule base.

    Attributes
    ----------
    premise : ndarray (2, n, 3)
        ``premise[input, mf] = (a, b, c)``: width a (> 0, input units), slope b (> 0, -),
        centre c (input units) of every generalised-bell MF.
    consequent : ndarray (n·n, 3)
        ``consequent[k] = (p, q, r)`` of rule ``k = i·n + j``: ``f_k = p·x1 + q·x2 + r``
        (output units per input unit, and output units for r).
    """

    premise: np.ndarray
    consequent: np.ndarray

    def __post_init__(self) -> None:
        premise = np.array(self.premise, dtype=float)
        consequent = np.array(self.consequent, dtype=float)
        if premise.ndim != 3 or premise.shape[0] != 2 or premise.shape[2] != 3 or premise.shape[1] < 1:
            raise ValueError(f"AnfisModel.premise must have shape (2, n, 3), got {premise.shape}")
        n = premise.shape[1]
        if consequent.shape != (n * n, 3):
            raise ValueError(f"AnfisModel.consequent must have shape ({n * n}, 3) for n={n}, got {consequent.shape}")
        if not np.all(np.isfinite(premise)) or not np.all(np.isfinite(consequent)):
            raise ValueError("AnfisModel parameters must be finite")
        if np.any(premise[:, :, 0] <= 0.0) or np.any(premise[:, :, 1] <= 0.0):
            raise ValueError("AnfisModel.premise: every width a and slope b must be > 0")
        premise.setflags(write=False)
        consequent.setflags(write=False)
        object.__setattr__(self, "premise", premise)
        object.__setattr__(self, "consequent", consequent)

    @property
    def n_mf(self) -> int:
        """Number of MFs per input."""
        return self.premise.shape[1]

    @property
    def n_rules(self) -> int:
        return self.n_mf**2

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Output for inputs ``x`` of shape (N, 2) (or (2,)); see :func:`evaluate`."""
        return evaluate(self, x)


@dataclass(frozen=True)
class TrainingResult:
    """What :func:`train` returns (MATLAB's ``[fis, trnError, stepSize, chkFIS, chkError]``).

    Attributes
    ----------
    best_train : AnfisModel
        The system of the epoch with the lowest training RMSE.
    best_check : AnfisModel or None
        The system of the epoch with the lowest checking RMSE (None without checking data).
    train_rmse, check_rmse : ndarray (epochs_run,)
        RMSE per epoch on the training and checking data (check_rmse empty without checking data).
    step_sizes : ndarray (epochs_run,)
        Step size used for the premise update of each epoch.
    initial : AnfisModel
        The starting system (grid-partition premise, consequents of its LSE).
    best_train_epoch, best_check_epoch : int
        1-based epoch numbers of the two kept systems (0 when none).
    """

    best_train: AnfisModel
    best_check: AnfisModel | None
    train_rmse: np.ndarray
    check_rmse: np.ndarray
    step_sizes: np.ndarray
    initial: AnfisModel
    best_train_epoch: int
    best_check_epoch: int


# --------------------------------------------------------------------------------------- checks


def check_inputs(x: object, name: str = "x") -> np.ndarray:
    """Return ``x`` as a float array of shape (N, 2), raising ValueError naming ``name`` otherwise."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) (columns: input 1, input 2), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty: at least one sample is needed")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} has a non-finite value (first in row {bad}); drop or repair such samples")
    return arr


def check_targets(y: object, n: int, name: str = "y") -> np.ndarray:
    """Return ``y`` as a float vector of length ``n``, raising ValueError naming ``name`` otherwise."""
    arr = np.asarray(y, dtype=float)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"{name} must be a vector of {n} targets (one per input row), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} has a non-finite value (first at index {bad}); drop or repair such samples")
    return arr


# ------------------------------------------------------------------------------ membership layer


def gbell(x: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Generalised bell ``1 / (1 + |(x − c)/a|^(2b))`` (broadcasting; a, b > 0)."""
    s = np.abs((np.asarray(x, dtype=float) - c) / a)
    return 1.0 / (1.0 + s ** (2.0 * b))


def gbell_partials(x: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """μ and its partial derivatives with respect to a, b and c (broadcasting).

    With ``s = |x − c|/a`` and ``μ(1 − μ) = μ²·s^(2b)``:
    ``∂μ/∂a = 2b·μ(1−μ)/a``, ``∂μ/∂b = −2·ln(s)·μ(1−μ)``, ``∂μ/∂c = 2b·μ²·s^(2b−1)·sign(x−c)/a``.
    At ``x = c`` the b- and c-derivatives are set to 0 (their limits for b > ½; MATLAB does the same).
    """
    d = np.asarray(x, dtype=float) - c
    s = np.abs(d) / a
    s2b = s ** (2.0 * b)
    mu = 1.0 / (1.0 + s2b)
    mu1m = mu * mu * s2b  # μ(1 − μ), computed without cancellation
    da = 2.0 * b * mu1m / a
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = s > 0.0
        ln_s = np.where(pos, np.log(np.where(pos, s, 1.0)), 0.0)
        db = -2.0 * ln_s * mu1m
        dc = np.where(pos, 2.0 * b * mu1m / np.where(pos, d, 1.0), 0.0)
    return mu, da, db, dc


def grid_premise(x: np.ndarray, n_mf: int = 4) -> np.ndarray:
    """Initial premise by grid partition over each input's data range (MATLAB ``genfis1``/``genfis``).

    For each input with range [lo, hi]: ``a = (hi − lo)/(2(n − 1))``, ``b = 2``, centres evenly
    spaced from lo to hi. A constant input (hi = lo) gets a = 1 in its units (MATLAB would divide by 0).

    Returns
    -------
    ndarray (2, n_mf, 3)
    """
    x = check_inputs(x)
    if int(n_mf) != n_mf or n_mf < 2:
        raise ValueError(f"n_mf must be an integer ≥ 2 (MFs per input), got {n_mf!r}")
    n_mf = int(n_mf)
    premise = np.empty((2, n_mf, 3))
    for i in range(2):
        lo, hi = float(x[:, i].min()), float(x[:, i].max())
        width = hi - lo
        premise[i, :, 0] = width / (2.0 * (n_mf - 1)) if width > 0.0 else 1.0
        premise[i, :, 1] = 2.0
        premise[i, :, 2] = np.linspace(lo, hi, n_mf)
    return premise


def memberships(premise: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Membership grades (N, n) of input 1 and of input 2."""
    p = premise
    mu1 = gbell(x[:, 0:1], p[0, :, 0], p[0, :, 1], p[0, :, 2])
    mu2 = gbell(x[:, 1:2], p[1, :, 0], p[1, :, 1], p[1, :, 2])
    return mu1, mu2


_TINY = np.finfo(float).tiny


def normalized_firing(premise: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Normalised firing strengths w̄ (N, n²), rule k = i·n + j."""
    mu1, mu2 = memberships(premise, x)
    w = (mu1[:, :, None] * mu2[:, None, :]).reshape(x.shape[0], -1)
    return w / np.maximum(w.sum(axis=1, keepdims=True), _TINY)


def regressor(premise: np.ndarray, x: np.ndarray) -> np.ndarray:
    """LSE regressor A (N, 3n²): row ``[w̄1·x1, w̄1·x2, w̄1, …]`` so that ``ŷ = A·θ``, θ = consequent.ravel()."""
    wn = normalized_firing(premise, x)
    n, r = wn.shape
    a = np.empty((n, r, 3))
    a[:, :, 0] = wn * x[:, 0:1]
    a[:, :, 1] = wn * x[:, 1:2]
    a[:, :, 2] = wn
    return a.reshape(n, 3 * r)


def evaluate(model: AnfisModel, x: object) -> np.ndarray:
    """ANFIS output ŷ (N,) for inputs ``x`` (N, 2) [caller's units]."""
    x = check_inputs(x)
    return regressor(model.premise, x) @ model.consequent.ravel()


def lse_consequent(premise: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares consequents (n², 3) for a fixed premise (the forward pass of hybrid learning)."""
    a = regressor(premise, x)
    theta, *_ = np.linalg.lstsq(a, y, rcond=None)
    return theta.reshape(-1, 3)


def premise_gradient(model: AnfisModel, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Gradient of ``E = Σ (y − ŷ)²`` with respect to the premise, and E itself.

    ``∂ŷ/∂w_k = (f_k − ŷ)/S`` with ``S = Σ w``; ``∂w_k/∂μ1_i = μ2_j`` for the rules using MF i of
    input 1 (and symmetrically); then the chain rule through :func:`gbell_partials`.

    Returns
    -------
    grad : ndarray (2, n, 3)
        ∂E/∂(a, b, c) of every MF.
    sse : float
        E at ``model`` [output units²].
    """
    p = model.premise
    n = p.shape[1]
    mu1, da1, db1, dc1 = gbell_partials(x[:, 0:1], p[0, :, 0], p[0, :, 1], p[0, :, 2])
    mu2, da2, db2, dc2 = gbell_partials(x[:, 1:2], p[1, :, 0], p[1, :, 1], p[1, :, 2])
    w = mu1[:, :, None] * mu2[:, None, :]
    s = np.maximum(w.sum(axis=(1, 2)), _TINY)
    cons = model.consequent.reshape(n, n, 3)
    f = x[:, 0, None, None] * cons[None, :, :, 0] + x[:, 1, None, None] * cons[None, :, :, 1] + cons[None, :, :, 2]
    yhat = (w * f).sum(axis=(1, 2)) / s
    err = y - yhat
    delta = -2.0 * err  # ∂E/∂ŷ per sample
    g = (f - yhat[:, None, None]) * (delta / s)[:, None, None]  # ∂E/∂w_ij
    de_dmu1 = np.einsum("nij,nj->ni", g, mu2)
    de_dmu2 = np.einsum("nij,ni->nj", g, mu1)
    grad = np.empty_like(p)
    grad[0, :, 0] = (de_dmu1 * da1).sum(axis=0)
    grad[0, :, 1] = (de_dmu1 * db1).sum(axis=0)
    grad[0, :, 2] = (de_dmu1 * dc1).sum(axis=0)
    grad[1, :, 0] = (de_dmu2 * da2).sum(axis=0)
    grad[1, :, 1] = (de_dmu2 * db2).sum(axis=0)
    grad[1, :, 2] = (de_dmu2 * dc2).sum(axis=0)
    return grad, float(err @ err)


# ------------------------------------------------------------------------------------ step size


def update_step_size(
    errors: np.ndarray,
    epoch: int,
    step: float,
    last_decrease: int,
    last_increase: int,
    decrease_rate: float = 0.9,
    increase_rate: float = 1.1,
) -> tuple[float, int, int]:
    """MATLAB's step-size rule after epoch ``epoch`` (0-based), from the training errors so far.

    As ``anfisUpdateStepSize`` in MATLAB's ``learning.c`` (and its documentation: "if the error
    undergoes two consecutive combinations of an increase followed by a decrease, the step size is
    multiplied by the decrease rate; if it decreases four times in a row, by the increase rate"):

    * decrease (×``decrease_rate``) when ``e[i] < e[i−1] > e[i−2] < e[i−3] > e[i−4]`` (two up–down
      swings) and at least 4 epochs passed since the last decrease;
    * otherwise increase (×``increase_rate``) when ``e[i] < e[i−1] < e[i−2] < e[i−3] < e[i−4]``
      (four straight decreases) and at least 4 epochs passed since the last increase;
    * at most one change per epoch; the "last change" epochs start at 0, so the first change can
      come after epoch index 4 (the fifth epoch).

    Returns
    -------
    (step, last_decrease, last_increase)
    """
    e = errors
    i = epoch
    if i - last_decrease >= 4 and decrease_rate != 1.0:
        if e[i] < e[i - 1] and e[i - 1] > e[i - 2] and e[i - 2] < e[i - 3] and e[i - 3] > e[i - 4]:
            return step * decrease_rate, i, last_increase
    if i - last_increase >= 4 and increase_rate != 1.0:
        if e[i] < e[i - 1] and e[i - 1] < e[i - 2] and e[i - 2] < e[i - 3] and e[i - 3] < e[i - 4]:
            return step * increase_rate, last_decrease, i
    return step, last_decrease, last_increase


# ------------------------------------------------------------------------------------- training


def split_half(x: object, y: object, mode: str = "alternate") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split samples half and half into training and checking data.

    ``mode="alternate"``: even-indexed samples train, odd-indexed check (MATLAB's demos,
    ``data(1:2:end,:)`` / ``data(2:2:end,:)``); ``mode="halves"``: the first ⌈N/2⌉ samples train,
    the rest check.

    Returns
    -------
    x_train, y_train, x_check, y_check
    """
    x = check_inputs(x)
    y = check_targets(y, x.shape[0])
    if x.shape[0] < 2:
        raise ValueError("split_half needs at least 2 samples")
    if mode == "alternate":
        return x[0::2], y[0::2], x[1::2], y[1::2]
    if mode == "halves":
        h = (x.shape[0] + 1) // 2
        return x[:h], y[:h], x[h:], y[h:]
    raise ValueError(f"split mode must be one of {SPLIT_MODES}, got {mode!r}")


def rmse(model: AnfisModel, x: np.ndarray, y: np.ndarray) -> float:
    """Root-mean-square error of ``model`` on (x, y) [output units] (paper's eq. 41, f − f̂)."""
    e = y - evaluate(model, x)
    return math.sqrt(float(e @ e) / e.shape[0])


def _clamp_premise(p: np.ndarray, a_min: np.ndarray) -> np.ndarray:
    p[:, :, 0] = np.maximum(p[:, :, 0], a_min[:, None])
    p[:, :, 1] = np.maximum(p[:, :, 1], B_MIN)
    return p


def premise_step(premise: np.ndarray, grad: np.ndarray, step: float, a_min: np.ndarray) -> np.ndarray:
    """One backward-pass move: ``premise − step·grad/‖grad‖`` (unchanged when ‖grad‖ = 0).

    Widths are then kept ≥ ``a_min`` (per input, input units) and slopes ≥ :data:`B_MIN`.
    """
    norm = float(np.sqrt(np.sum(grad * grad)))
    if norm > 0.0 and math.isfinite(norm):
        return _clamp_premise(premise - step * grad / norm, a_min)
    return premise.copy()


def train(
    x_train: object,
    y_train: object,
    x_check: object | None = None,
    y_check: object | None = None,
    *,
    n_mf: int = 4,
    epochs: int = 2,
    step_size: float = 0.01,
    decrease_rate: float = 0.9,
    increase_rate: float = 1.1,
    error_goal: float = 0.0,
    initial_premise: np.ndarray | None = None,
) -> TrainingResult:
    """Hybrid learning (LSE forward, normalised-gradient premise step backward), as MATLAB ``anfis``.

    Parameters
    ----------
    x_train, y_train : (N, 2), (N,)
        Training inputs and targets.
    x_check, y_check : (M, 2), (M,), optional
        Checking data; without it only the minimum-training-error system is returned.
    n_mf : int
        MFs per input for the grid-partition initial premise (ignored with ``initial_premise``).
    epochs : int
        Maximum number of epochs (the paper: 2).
    step_size : float
        Initial premise step length η (MATLAB InitialStepSize, 0.01).
    decrease_rate, increase_rate : float
        Step-size factors (MATLAB 0.9, 1.1); see :func:`update_step_size`.
    error_goal : float
        Stop once the minimum training RMSE is ≤ this (MATLAB ErrorGoal, 0).
    initial_premise : ndarray (2, n, 3), optional
        Start from this premise instead of the grid partition.

    Returns
    -------
    TrainingResult
    """
    xt = check_inputs(x_train, "x_train")
    yt = check_targets(y_train, xt.shape[0], "y_train")
    has_check = x_check is not None or y_check is not None
    if has_check:
        if x_check is None or y_check is None:
            raise ValueError("give both x_check and y_check, or neither")
        xc = check_inputs(x_check, "x_check")
        yc = check_targets(y_check, xc.shape[0], "y_check")
    if int(epochs) != epochs or epochs < 1:
        raise ValueError(f"epochs must be an integer ≥ 1, got {epochs!r}")
    for name, value in (("step_size", step_size), ("decrease_rate", decrease_rate), ("increase_rate", increase_rate)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    if not (math.isfinite(error_goal) and error_goal >= 0.0):
        raise ValueError(f"error_goal must be finite and ≥ 0, got {error_goal!r}")

    if initial_premise is None:
        premise = grid_premise(xt, n_mf)
    else:
        premise = np.array(initial_premise, dtype=float)
        if premise.ndim != 3 or premise.shape[0] != 2 or premise.shape[2] != 3:
            raise ValueError(f"initial_premise must have shape (2, n, 3), got {premise.shape}")
    span = xt.max(axis=0) - xt.min(axis=0)
    a_min = np.where(span > 0.0, span, 1.0) * A_MIN_FRACTION
    premise = _clamp_premise(premise, a_min)

    epochs = int(epochs)
    trn_err = np.full(epochs, np.nan)
    chk_err = np.full(epochs, np.nan) if has_check else np.empty(0)
    steps = np.full(epochs, np.nan)
    best_trn = best_chk = None
    best_trn_epoch = best_chk_epoch = 0
    min_trn = min_chk = math.inf
    last_dec = last_inc = 0
    ss = float(step_size)
    initial = None
    run = epochs
    for i in range(epochs):
        model = AnfisModel(premise, lse_consequent(premise, xt, yt))
        if initial is None:
            initial = model
        grad, sse = premise_gradient(model, xt, yt)
        trn_err[i] = math.sqrt(sse / xt.shape[0])
        if trn_err[i] < min_trn:
            min_trn, best_trn, best_trn_epoch = trn_err[i], model, i + 1
        if has_check:
            chk_err[i] = rmse(model, xc, yc)
            if chk_err[i] < min_chk:
                min_chk, best_chk, best_chk_epoch = chk_err[i], model, i + 1
        if min_trn <= error_goal:
            run = i + 1
            break
        premise = premise_step(premise, grad, ss, a_min)
        steps[i] = ss
        ss, last_dec, last_inc = update_step_size(trn_err, i, ss, last_dec, last_inc, decrease_rate, increase_rate)

    return TrainingResult(
        best_train=best_trn,
        best_check=best_chk,
        train_rmse=trn_err[:run],
        check_rmse=chk_err[:run] if has_check else chk_err,
        step_sizes=steps[:run],
        initial=initial,
        best_train_epoch=best_trn_epoch,
        best_check_epoch=best_chk_epoch,
    )
