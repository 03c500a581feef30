"""ANFIS figures: training time per epoch, evaluation time per control step, and a side-by-side
run with anfis-toolbox (PyPI) on the same data.

Run: ``python bench/anfis.py`` (``--skip-toolbox`` without anfis-toolbox installed). Every figure
says how it was measured; timings are wall-clock (time.perf_counter), best of several repeats,
on whatever machine runs this, so they are printed, never asserted.

Targets (issue 4): ≤ 50 ms per epoch for 16 rules and 10⁴ samples; ≤ 20 µs for the three
channels of one vehicle's control step.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from quadcosim.controller.laws import anfis as A
from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController
from quadcosim.controller.laws.types import AttitudeReference, VehicleState


def _best(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def synthetic(n: int, seed: int = 0):
    """sin(2x)·cos(1.5y) + y²/2 on [−1, 1]², n samples."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 2))
    return x, np.sin(2 * x[:, 0]) * np.cos(1.5 * x[:, 1]) + 0.5 * x[:, 1] ** 2


def bench_epoch(n: int = 10_000, epochs: int = 20, repeats: int = 3) -> None:
    x, y = synthetic(2 * n)
    xt, yt, xc, yc = A.split_half(x, y)
    t_train = _best(lambda: A.train(xt, yt, epochs=epochs), repeats) / epochs
    t_both = _best(lambda: A.train(xt, yt, xc, yc, epochs=epochs), repeats) / epochs
    print(f"training, 16 rules, {n} training samples: {t_train * 1e3:.1f} ms per epoch "
          f"({t_both * 1e3:.1f} ms with the RMSE on {len(yc)} checking samples)  [target ≤ 50 ms]")
    print(f"  measured: train(epochs={epochs}) wall time / {epochs}, best of {repeats}; "
          "one epoch = regressor + lstsq (48 unknowns) + analytic gradient + premise step")


def bench_step(calls: int = 100_000, repeats: int = 5) -> None:
    ctl = AnfisAttitudeController()
    ev = ctl.evaluate

    def raw():
        for _ in range(calls):
            ev(0.05, -0.2, -0.03, 0.1, 0.2, 0.05)

    t_raw = _best(raw, repeats) / calls
    state = VehicleState(0.0, np.zeros(3), np.zeros(3), np.array([0.05, -0.03, 0.2]), np.array([-0.2, 0.1, 0.05]))
    ref = AttitudeReference(np.zeros(3))
    n_full = calls // 5

    def full():
        for _ in range(n_full):
            ctl(state, ref, 0.004)

    t_full = _best(full, repeats) / n_full
    print(f"evaluation, three channels (roll, pitch, yaw) of one control step: {t_raw * 1e6:.1f} µs  [target ≤ 20 µs]")
    print(f"  measured: AnfisAttitudeController.evaluate(e, ė × 3) in a loop of {calls} calls, best of {repeats}")
    print(f"  whole inner-loop call (state unpack, checks, Euler rates, wrap, clamp): {t_full * 1e6:.1f} µs "
          f"(loop of {n_full} calls, best of {repeats})")


def teacher_roll_data():
    """Roll-channel (e, ė, U2) of the backstepping teacher over the shipped operating points."""
    from pathlib import Path

    from quadcosim.training import train as training

    path = Path(__file__).resolve().parents[1] / "scenarios" / "training" / "default.toml"
    settings, points, _ = training.load_points(path)
    data = training.fly_points(points, settings)
    return training.split_channel([d["roll"] for d in data], settings.split)


def compare(name: str, xt, yt, xc, yc, epochs: int) -> None:
    t = time.perf_counter()
    ours = A.train(xt, yt, xc, yc, epochs=epochs)
    t_ours = time.perf_counter() - t
    line = (f"  quadcosim     : train RMSE {ours.train_rmse[-1]:.5g}, check RMSE {ours.check_rmse[-1]:.5g} "
            f"(min {ours.check_rmse.min():.5g} at epoch {ours.best_check_epoch}), {t_ours * 1e3:.0f} ms")
    print(f"{name}, {len(yt)} training / {len(yc)} checking samples, {epochs} epochs, 4×4 gbell grid, step 0.01:")
    print(line)
    try:
        from anfis_toolbox import ANFISRegressor
    except ImportError:
        print("  anfis-toolbox : not installed (pip install -e '.[bench]', the bench extra)")
        return
    reg = ANFISRegressor(
        n_mfs=4, mf_type="bell", init="grid", overlap=0.0, margin=0.0,
        optimizer="hybrid", learning_rate=0.01, epochs=epochs, batch_size=None, shuffle=False, verbose=False,
    )  # fmt: skip
    t = time.perf_counter()
    reg.fit(xt, yt)
    t_tb = time.perf_counter() - t
    rt = math.sqrt(float(np.mean((reg.predict(xt).ravel() - yt) ** 2)))
    rc = math.sqrt(float(np.mean((reg.predict(xc).ravel() - yc) ** 2)))
    print(f"  anfis-toolbox : train RMSE {rt:.5g}, check RMSE {rc:.5g}, {t_tb * 1e3:.0f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-toolbox", action="store_true", help="skip the anfis-toolbox comparison")
    ap.add_argument("--skip-teacher", action="store_true", help="skip the comparison on teacher data (flies the FMU)")
    args = ap.parse_args(argv)
    bench_epoch()
    bench_step()
    if args.skip_toolbox:
        return 0
    print("side by side (same data, MATLAB-style initial MFs: a = range/(2(n−1)), b = 2, centres min→max;")
    print("  anfis-toolbox: grid init, bell MFs, overlap 0, margin 0, its 'hybrid' trainer = LSE + fixed-rate")
    print("  gradient step; ours: LSE + normalised-gradient step with MATLAB's adaptive step size;")
    print("  wall time of one fit each, RMSE after the last epoch):")
    x, y = synthetic(10_000, seed=1)
    xt, yt, xc, yc = A.split_half(x, y)
    for epochs in (2, 50):
        compare("synthetic sin(2x)cos(1.5y)+y²/2", xt, yt, xc, yc, epochs)
    if not args.skip_teacher:
        compare("teacher roll channel (e, ė) → U2 [N]", *teacher_roll_data(), epochs=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
