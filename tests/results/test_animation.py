"""The flight animation of a real run with moving obstacles: a GIF that opens, moves, and repeats."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from quadcosim.results import animation as A
from quadcosim.results.load import Run, VehicleRun, load_run

from short_flights import fly


@pytest.fixture(scope="module")
def moving_run(tmp_path_factory):
    """paper_scenario2_moving for 30 s: the team with a slow UAV ahead and one coming head-on."""
    return load_run(fly(tmp_path_factory.mktemp("moving"), "paper_scenario2_moving", 30.0))


def frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")).astype(int))
        return out


def near(frame: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    return np.abs(frame - np.array(rgb)).max(axis=2) <= tol


def test_gif_opens_with_bounded_frames_the_stated_size_and_loops(moving_run, tmp_path):
    assert [v.role for v in moving_run.obstacles()] == ["obstacle", "obstacle"]
    path = A.write_animation(moving_run, tmp_path / "flight.gif")
    assert path == tmp_path / "flight.gif"
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == A.SIZE_PX
        assert im.n_frames == len(A.frame_times(moving_run)) == A.MAX_FRAMES  # 30 s at 20 fps is more
        assert im.info.get("loop") == 0
        im.seek(im.n_frames - 1)
        assert im.info["duration"] == A.HOLD_LAST * 1000
    seq = frames(path)
    # the picture moves: trails grow, the vehicles and the obstacles with their circles travel
    changed = [np.abs(a - b).max(axis=2).astype(bool).mean() for a, b in itertools.pairwise(seq)]
    assert min(changed) > 0
    # the first moving obstacle (drawn tab:red) and the leader (tab:blue) are in every frame
    for f in (seq[0], seq[len(seq) // 2], seq[-1]):
        assert near(f, (214, 39, 40)).sum() > 20
        assert near(f, (31, 119, 180)).sum() > 20
    # where the leader was half-way: nothing there in the first frame, its trail in the last
    leader = moving_run.leader()
    times = A.frame_times(moving_run)
    k = len(times) // 2
    x, y = (np.interp(times[k], leader.t, leader.data[c]) for c in ("x", "y"))
    assert not near(around(seq[0], moving_run, x, y), (31, 119, 180), 60).any()
    assert near(around(seq[-1], moving_run, x, y), (31, 119, 180), 60).any()
    # each moving obstacle is drawn where its own telemetry puts it at that frame's time
    for ob, rgb in zip(moving_run.obstacles(), ((214, 39, 40), (105, 105, 105))):
        for j in (0, k, len(times) - 1):
            x, y = (np.interp(times[j], ob.t, ob.data[c]) for c in ("x", "y"))
            assert near(around(seq[j], moving_run, x, y), rgb, 30).sum() >= 4, (ob.name, j)


def around(frame: np.ndarray, run: Run, x: float, y: float, r: int = 2) -> np.ndarray:
    """The pixels within ``r`` of the point (x, y) [m] of the plot."""
    (x0, x1), (y0, y1) = A.view_limits(run)
    w, h = A.SIZE_PX
    left, bottom, width, height = A.AXES_RECT
    col = round(w * (left + width * (x - x0) / (x1 - x0)))
    row = round(h * (1 - bottom - height * (y - y0) / (y1 - y0)))
    return frame[row - r:row + r + 1, col - r:col + r + 1]


def test_same_run_gives_the_same_bytes_and_frames_follow_the_options(moving_run, tmp_path):
    a = A.write_animation(moving_run, tmp_path / "a.gif")
    b = A.write_animation(moving_run, tmp_path / "b.gif")
    assert a.read_bytes() == b.read_bytes()
    few = A.write_animation(moving_run, tmp_path / "few.gif", max_frames=12)
    with Image.open(few) as im:
        assert im.n_frames == 12
    slow = A.write_animation(moving_run, tmp_path / "slow.gif", fps=0.2)  # one frame per 5 s of flight
    with Image.open(slow) as im:
        t = A.frame_times(moving_run, fps=0.2)
        assert im.n_frames == len(t) == int((t[-1] - t[0]) * 0.2) + 1
        assert im.info["duration"] == 5000
    with pytest.raises(ValueError, match="max_frames"):
        A.write_animation(moving_run, tmp_path / "bad.gif", max_frames=1)


def test_no_positions_no_animation(tmp_path):
    run = Run(folder=tmp_path, scenario=None,
              vehicles=(VehicleRun(1, "leader", "leader", {"t": np.arange(5.0)}),))
    assert A.write_animation(run, tmp_path / "none.gif") is None
    assert not (tmp_path / "none.gif").exists()
