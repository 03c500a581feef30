"""What the autopilots fly on, measured: control jitter and the altitude limit cycle in cruise
for each state source and both inner loops.

For ``state_source`` in ``ground_truth`` (``ODOMETRY``, float32), ``hil_state``
(``HIL_STATE_QUATERNION``, position quantised to 1e-7°, velocity to 1 cm/s) and both inner
loops, it flies paper scenario 1 (60 s, lockstep, no figures) and prints, for the leader in
cruise (the rows where the leader's reference moves at the path speed and the run is past its
first 10 s):

- the pitch and roll controls ``U3``, ``U2``: mean, standard deviation, and the standard
  deviation over the mean's magnitude (the issue's target: below 5 % on ground truth);
- the step-to-step change of the pitch reference ``theta_ref`` (its saw-tooth);
- the altitude error ``z − z_ref``: peak to peak (the limit cycle's amplitude).

Then, with ``--metrics``, each paper scenario flown on each state source (ANFIS): the leader's
tracking RMSE, the followers' formation RMSE after convergence, the minimum separation, the
closest approach to an obstacle and the longest disturbance rejection time (``metrics.json``).

Run: ``python bench/state_sources.py [--metrics]`` (about 20 s of flights on an idle 2-core
machine; ``--metrics`` about 2 minutes more).
"""

from __future__ import annotations

import os
import sys
import tempfile

import numpy as np


def cruise(frame, speed: float):
    """The leader's cruise rows: reference speed within 1 % of the path speed, after 10 s."""
    vref = np.gradient(frame["x_ref"].to_numpy(), frame.index.to_numpy())
    keep = (np.abs(vref - speed) < 0.01 * speed) & (frame.index.to_numpy() > 10.0)
    return frame[keep]


PAPER = ("paper_scenario1", "paper_scenario2_static", "paper_scenario2_moving", "paper_disturbance")


def metrics_table(tmp: str) -> None:
    """The paper scenarios' headline metrics on each state source (ANFIS inner loop)."""
    import quadcosim

    root = os.path.join(os.path.dirname(__file__), "..", "scenarios")
    print(f"\n{'scenario':<24}{'state source':<14}{'leader RMSE [m]':>16}{'formation RMSE [m]':>19}"
          f"{'min sep. [m]':>13}{'obstacle [m]':>13}{'rejection [s]':>14}")  # fmt: skip
    for name in PAPER:
        base = quadcosim.load_scenario(os.path.join(root, f"{name}.toml"))
        for source in ("ground_truth", "hil_state"):
            m = quadcosim.run(quadcosim.replace_in(base, state_source=source), out=tmp, figures=False).metrics
            rmse = [f["rmse_after_convergence_m"] for f in m["formation"]["followers"].values()]
            rmse = max((r for r in rmse if r is not None), default=float("nan"))
            obstacles = [o["min_distance_m"] for o in (m.get("obstacles") or {}).get("obstacles", {}).values()]
            rejection = [d["rejection_time_s"] for d in m.get("disturbances") or [] if d.get("rejection_time_s") is not None]
            fmt = lambda v: f"{v:.4g}" if v == v else "-"  # noqa: E731
            print(f"{name:<24}{source:<14}{fmt(m['vehicles']['leader']['tracking_rmse_m']['xyz']):>16}{fmt(rmse):>19}"
                  f"{fmt(m['separation']['min_distance_m']):>13}{fmt(min(obstacles, default=float('nan'))):>13}"
                  f"{fmt(max(rejection, default=float('nan'))):>14}")  # fmt: skip


def main() -> int:
    import quadcosim

    base = quadcosim.load_scenario(os.path.join(os.path.dirname(__file__), "..", "scenarios", "paper_scenario1.toml"))
    print(f"bench/state_sources.py: paper scenario 1, 60 s, leader in cruise; load {os.getloadavg()[0]:.2f} at start")
    print(f"{'state source':<14}{'inner loop':<14}{'U3 mean [N]':>12}{'U3 std':>10}{'std/|mean|':>11}"
          f"{'U2 std':>10}{'dθ_ref p2p':>12}{'z err p2p [m]':>15}{'rows':>7}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="qcs_bench_sources_") as tmp:
        for source in ("ground_truth", "hil_state"):
            for inner in ("anfis", "backstepping"):
                sc = quadcosim.replace_in(base, state_source=source, controller=inner)
                run = quadcosim.run(sc, out=tmp, figures=False)
                c = cruise(run.telemetry("leader"), sc.path.speed)
                u3, u2 = c["U3"], c["U2"]
                dth = np.diff(c["theta_ref"].to_numpy())
                z = (c["z"] - c["z_ref"]).to_numpy()
                print(f"{source:<14}{inner:<14}{u3.mean():>12.5f}{u3.std():>10.5f}{u3.std() / abs(u3.mean()):>10.1%}"
                      f"{u2.std():>10.5f}{np.ptp(dth):>12.2e}{np.ptp(z):>15.2e}{len(c):>7}")  # fmt: skip
        if "--metrics" in sys.argv[1:]:
            metrics_table(tmp)
    print(f"load {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
