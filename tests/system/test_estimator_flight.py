"""The team flying on its own state estimates (``state_source = "estimator"``) with noisy
sensors, end to end: real FMU, real MAVLink, the estimator fed only HIL_SENSOR and HIL_GPS."""

from __future__ import annotations

import pytest

from quadcosim.results.load import load_run

pytestmark = pytest.mark.slow


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_formation_holds_on_estimates_and_reruns_are_identical(tmp_path, port_offset, flight):
    a, m = flight("scenario1_estimator", tmp_path / "a", duration=20.0, port_offset=port_offset)
    b, _ = flight("scenario1_estimator", tmp_path / "b", duration=20.0, port_offset=port_offset)
    assert a.status == b.status == "done"
    # the GPS fix is fused at a fixed point of the lockstep, so estimates, and the flight, do
    # not depend on how the bytes were split on the way
    ta, tb = _tree(a.folder), _tree(b.folder)
    assert sorted(k for k in ta if ta[k] != tb[k]) == ["timing.json"]
    f = m["formation"]
    # joined within the join time and held to decimetres: the estimator's errors (GPS noise
    # 0.3 m, filtered) are what the followers track with
    assert f["t_converged_s"] is not None and f["t_converged_s"] <= 20.0
    assert f["rmse_after_convergence_m"] <= 0.3
    assert m["separation"]["min_distance_m"] >= 5.0
    run = load_run(a.folder)
    leader = run.leader()
    assert abs(leader.data["z"][-1] + 10.0) < 0.5  # at the formation altitude by the truth
    # flying on estimates, not on the truth: with the ground truth the same team holds its
    # slots to millimetres (the paper's scenario 1 test asks 5 cm)
    assert f["rmse_after_convergence_m"] > 0.01
    # what they flew on is logged next to the truth: decimetres of position, mrad of attitude
    for name, v in m["vehicles"].items():
        e = v["estimation_error"]
        assert 0.0 < e["position_m"]["rms"] < 0.2, name
        assert e["velocity_m_s"]["rms"] < 0.1, name
        assert all(e["attitude_rad"][a]["rms"] < 0.01 for a in ("phi", "theta", "psi")), name
    assert "x_est" in leader.data and "psi_est" in leader.data
