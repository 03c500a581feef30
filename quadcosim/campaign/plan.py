"""The runs a campaign makes: every draw at every grid point, flown by every pairing value.

Run ids count from 0 in the order draws → grid points → pairing values, so an interrupted
campaign has flown whole pairs of its first draws. Random values are reproducible: draw ``d``
of the ``k``-th parameter comes from ``numpy.random.default_rng([seed, d, k])``, so it does
not depend on the other parameters, on the grid, on the pairing or on how many draws there
are (raising ``runs`` adds draws and keeps the first ones). Every pairing value and grid point
of a draw flies the same random values: that is the pairing.

Each run's scenario is the base scenario's data as its file holds it (so defaults that depend
on other keys — the triangle's offsets from the team, the sensors' seed from ``seed`` — are
derived again), with the overrides, the draw's values and the pairing value set
(:func:`quadcosim.campaign.keys.set_key`; ``team.size`` first), validated again by the scenario
schema: a bad value is refused before anything flies, naming the field and the campaign entry
that set it.
"""

from __future__ import annotations

import copy
import itertools
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadcosim.campaign import keys as keypaths
from quadcosim.campaign.schema import (
    Campaign,
    CampaignError,
    Parameter,
    magnitude_range,
)
from quadcosim.core.schema.common import toml_value
from quadcosim.core.schema.scenario import (
    Scenario,
    ScenarioError,
    dump_scenario,
    parse_scenario,
)

#: most problems listed when runs do not validate (the same problem of many runs is one line)
MAX_LISTED = 20


@dataclass(frozen=True)
class PlannedRun:
    """One run of a campaign.

    Attributes
    ----------
    run_id : int
        Its place in the plan (0-based).
    draw : int
        The random draw it flies.
    point : int
        Its grid point (0-based; 0 when there is no grid).
    seed : int
        The scenario's ``seed`` in this run.
    values : dict
        Every varied key → its value in this run (parameters in file order, then the pairing key).
    scenario : Scenario
        The validated scenario it flies.
    """

    run_id: int
    draw: int
    point: int
    seed: int
    values: dict[str, Any]
    scenario: Scenario

    @property
    def name(self) -> str:
        """The run's folder name, ``r<run id>`` (zero-padded to 5 digits)."""
        return run_name(self.run_id)

    def scenario_toml(self) -> str:
        """The scenario as TOML text, every default filled in."""
        return dump_scenario(self.scenario)

    def label(self) -> str:
        """``run 3 (draw 1, controller='backstepping')``: the run in a few words."""
        vals = ", ".join(f"{k}={_short(v)}" for k, v in self.values.items())
        return f"run {self.run_id} (draw {self.draw}{', ' + vals if vals else ''})"


def run_name(run_id: int) -> str:
    """The folder name of run ``run_id``."""
    return f"r{run_id:05d}"


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list) and all(isinstance(x, float) for x in v):
        return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
    return repr(v)


#: draws' scenario seeds stay below this: a run's ULog stores its seed as a 32-bit signed parameter
SEED_LIMIT = 2**31


def draw_seed(seed: int, draw: int) -> int:
    """The scenario seed of draw ``draw`` (``scenario_seed = "draw"``): 31 bits of numpy's
    ``SeedSequence([seed, draw])`` (below :data:`SEED_LIMIT`)."""
    return int(np.random.SeedSequence([seed, draw]).generate_state(1)[0]) % SEED_LIMIT


def draw_value(p: Parameter, seed: int, draw: int, index: int) -> Any:
    """Draw ``draw`` of random parameter ``p``, the ``index``-th parameter of its campaign."""
    rng = np.random.default_rng([seed, draw, index])
    if p.kind == "uniform":
        lo, hi = p.uniform  # type: ignore[misc]
        return float(rng.uniform(lo, hi))
    if p.kind == "normal":
        mean, std = p.normal  # type: ignore[misc]
        x = float(rng.normal(mean, std))
        return float(min(max(x, p.clip[0]), p.clip[1])) if p.clip is not None else x
    if p.kind == "choice":
        choices = list(p.choices or ())
        weights = None
        if p.weights is not None:
            w = np.asarray(p.weights, dtype=float)
            weights = w / w.sum()
        return toml_value(copy.deepcopy(choices[int(rng.choice(len(choices), p=weights))]))
    if p.kind == "direction":
        if p.direction == "sphere":
            v = rng.normal(size=3)
            while not np.linalg.norm(v) > 1e-12:
                v = rng.normal(size=3)
            unit = v / np.linalg.norm(v)
        else:
            a = rng.uniform(0.0, 2.0 * math.pi)
            unit = np.array([math.cos(a), math.sin(a), 0.0])
        lo, hi = magnitude_range(p.magnitude)  # type: ignore[misc]
        mag = lo if lo == hi else float(rng.uniform(lo, hi))
        return [float(c) for c in mag * unit]
    raise ValueError(f"parameter of kind {p.kind!r} is not random")


def grid_points(campaign: Campaign) -> list[dict[str, Any]]:
    """Every combination of the grid parameters' values, as key → value (one empty point without a grid)."""
    axes = []
    for p in campaign.parameters:
        if p.kind != "values":
            continue
        if p.key is not None:
            axes.append([{p.key: toml_value(v)} for v in p.values or ()])
        else:
            axes.append([dict(zip(p.keys, (toml_value(x) for x in v))) for v in p.values or ()])
    return [dict(kv for d in combo for kv in d.items()) for combo in itertools.product(*axes)]


def base_data(campaign: Campaign) -> tuple[dict[str, Any], Path]:
    """The base scenario's data as its file holds it, and the file's folder."""
    path = Path(campaign.campaign.scenario)
    return tomllib.loads(path.read_text(encoding="utf-8-sig")), path.parent


def run_values(campaign: Campaign, draw: int, point: dict[str, Any], pair: Any | None) -> dict[str, Any]:
    """Every varied key → value of one run (parameters in file order, then the pairing key)."""
    out: dict[str, Any] = {}
    for index, p in enumerate(campaign.parameters):
        if p.kind == "values":
            for k in p.targets:
                out[k] = point[k]
        else:
            out[p.key] = draw_value(p, campaign.campaign.seed, draw, index)  # type: ignore[index]
    if campaign.pairing is not None:
        out[campaign.pairing.key] = toml_value(pair)
    return out


def _origins(campaign: Campaign) -> dict[str, str]:
    """Scenario key → the campaign entry that sets it (for error messages)."""
    out = {k: f'overrides."{k}"' for k in campaign.overrides}
    for i, p in enumerate(campaign.parameters):
        for k in p.targets:
            out[k] = f"parameters[{i}]"
    if campaign.pairing is not None:
        out[campaign.pairing.key] = "pairing"
    return out


def _origin_of(field: str, origins: dict[str, str]) -> str | None:
    """The campaign entry behind an error at scenario ``field``: the one setting that key, else
    the nearest table above it (``team[2].name`` missing after ``team[2].position`` was set),
    else a key below it; None when the base scenario alone is to blame."""
    try:
        parts = keypaths.parse_key(field)
    except keypaths.KeyPathError:
        return None
    for depth in range(len(parts), 0, -1):
        here = keypaths.format_key(parts[:depth])
        for k, where in origins.items():
            if k == here or k.startswith(here + ".") or k.startswith(here + "["):
                return where
    return None


def build_scenario(base: dict[str, Any], assignments: Iterable[tuple[str, Any]], source: str,
                   folder: Path) -> Scenario:  # fmt: skip
    """The base scenario data with ``assignments`` (key, value) set (``team.size`` first), validated.

    Raises
    ------
    keypaths.KeyPathError
        A key addresses nothing in the data (the message says why).
    ScenarioError
        The result is not a valid scenario.
    """
    data = copy.deepcopy(base)
    ordered = sorted(assignments, key=lambda kv: kv[0] != keypaths.TEAM_SIZE)
    for k, v in ordered:
        try:
            keypaths.set_key(data, k, v)
        except keypaths.KeyPathError as exc:
            raise keypaths.KeyPathError(f"{k}: {exc}") from None
    return parse_scenario(data, source, base=folder)


def make_plan(campaign: Campaign, runs: int | None = None) -> list[PlannedRun]:
    """Every run of ``campaign`` (its first ``runs`` draws when given), each scenario validated.

    Raises
    ------
    CampaignError
        Some runs' scenarios are not valid: each problem once, with the campaign entry that set
        the field and the runs it concerns.
    """
    n_draws = campaign.campaign.runs if runs is None else runs
    base, folder = base_data(campaign)
    base_seed = base.get("seed", 0)
    origins = _origins(campaign)
    points = grid_points(campaign)
    pairs = list(campaign.pairing.values) if campaign.pairing is not None else [None]
    plan: list[PlannedRun] = []
    problems: dict[tuple[str, str], list[int]] = {}
    run_id = 0
    for draw in range(n_draws):
        seed = draw_seed(campaign.campaign.seed, draw) if campaign.campaign.scenario_seed == "draw" else base_seed
        for p_index, point in enumerate(points):
            for pair in pairs:
                values = run_values(campaign, draw, point, pair)
                assignments = [*campaign.overrides.items(), *values.items()]
                if campaign.campaign.scenario_seed == "draw":
                    assignments.append(("seed", seed))
                try:
                    sc = build_scenario(base, assignments, f"run {run_id}", folder)
                except keypaths.KeyPathError as exc:
                    field = str(exc).split(":", 1)[0]
                    problems.setdefault((str(exc), origins.get(field, "overrides")), []).append(run_id)
                except ScenarioError as exc:
                    for line in exc.errors:
                        where = _origin_of(line.split(":", 1)[0], origins) or "campaign.scenario (the base scenario)"
                        problems.setdefault((line, where), []).append(run_id)
                else:
                    plan.append(PlannedRun(run_id, draw, p_index, int(sc.seed), values, sc))
                run_id += 1
    if problems:
        lines = [f"{text} [set by {where}; {_runs_text(ids)}]" for (text, where), ids in list(problems.items())[:MAX_LISTED]]
        if len(problems) > MAX_LISTED:
            lines.append(f"... and {len(problems) - MAX_LISTED} more problem(s)")
        raise CampaignError(lines, campaign.name)
    return plan


def _runs_text(ids: list[int]) -> str:
    head = ", ".join(str(i) for i in ids[:8])
    return f"run{'s' if len(ids) > 1 else ''} {head}{f' and {len(ids) - 8} more' if len(ids) > 8 else ''}"


def campaign_size(campaign: Campaign, runs: int | None = None) -> int:
    """How many runs the campaign makes (without building them)."""
    n_draws = campaign.campaign.runs if runs is None else runs
    pairs = len(campaign.pairing.values) if campaign.pairing is not None else 1
    return n_draws * len(grid_points(campaign)) * pairs
