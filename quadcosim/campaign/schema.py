"""The campaign file: what a campaign flies and collects, as frozen pydantic models.

A campaign file is TOML with a ``[campaign]`` table (that is how ``quadcosim validate`` tells
it from a scenario), under ``scenarios/campaigns/``:

* ``[campaign]``: its name, the base ``scenario`` (a path relative to the campaign file), the
  number of random draws ``runs``, the ``seed`` of the draws, the per-run ``time_limit``, the
  ``retries`` (at most one) and which run folders to ``keep``;
* ``[overrides]``: scenario keys set in every run (``duration = 20.0``,
  ``"disturbances[0].vehicle" = "leader"``; sub-tables are walked into);
* ``[[parameters]]``: one per varied key (or zipped keys): a grid (``values``) or a seeded
  random draw (``uniform``, ``normal``, ``choice``, or a ``direction`` scaled by a ``magnitude``);
* ``[pairing]``: a key and its values, each flying the same draws (e.g. both inner loops);
* ``[[metrics]]``: what to collect from each run's ``metrics.json`` (or ``timing.json``);
* ``[statistics]``: the paired test of a paired campaign.

:func:`load_campaign` validates everything and raises one :class:`CampaignError` listing every
problem as ``field.path: what is wrong; allowed: ...``, as scenario files do; the runs the file
makes are then checked one by one against the scenario schema
(:func:`quadcosim.campaign.plan.make_plan`). :func:`dump_campaign` writes the file back with
every default filled in (the campaign's results folder keeps it as ``campaign.toml``).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError, ValidationInfo, field_validator, model_validator

from quadcosim.campaign import keys as keypaths
from quadcosim.core.schema.common import (
    MAX_TIME,
    NAME_ALLOWED,
    Integer,
    Name,
    Number,
    SchemaModel,
    Text,
    choice,
    integer,
    is_number,
    number,
    type_name,
    vector,
)
from quadcosim.core.schema.common import key as declare
from quadcosim.core.schema.errors import Loc, SchemaError, problem, problems
from quadcosim.core.schema.messages import messages

KEEP = ("failed", "all", "none")
SCENARIO_SEEDS = ("draw", "base")
SOURCES = ("metrics", "timing")
REDUCERS = ("sum", "mean", "max", "min")
BETTER = ("lower", "higher")
TESTS = ("wilcoxon", "none")
DIRECTIONS = ("sphere", "horizontal")
#: the keys of a [[parameters]] table that say how its key varies (exactly one per table)
KINDS = ("values", "uniform", "normal", "choice", "direction")
#: most runs a campaign file may make
MAX_RUNS = 100_000

_METRIC_PART = r"(?:[A-Za-z0-9_-]+|\*|\{[^{}]+\})"
_METRIC_PATH = re.compile(rf"{_METRIC_PART}(?:\.{_METRIC_PART}|\[(?:\d+|\*)\])*")
_PLACEHOLDER = re.compile(r"\{([^{}]+)\}")
METRIC_PATH_ALLOWED = ("a path into metrics.json (or timing.json): names joined by '.', list entries as [i], '*' for "
                       "every entry (with reduce), {scenario key} for a value of the run's scenario, e.g. "
                       "formation.rmse_after_convergence_m, disturbances[0].rejection_time_s, "
                       "vehicles.*.control_effort.rotor, vehicles.{disturbances[0].vehicle}.control_effort.U2")


class CampaignError(SchemaError):
    """A campaign file is invalid. ``errors`` lists every problem as ``field.path: problem; allowed: ...``."""

    def __init__(self, errors: list[str], source: str = "campaign") -> None:
        super().__init__(errors, source)


def _scenario_key(v: str) -> str:
    if not keypaths.is_key(v):
        raise problem(f"{v!r} is not a scenario key", keypaths.KEY_ALLOWED)
    return v


def _base_scenario(v: str, info: ValidationInfo) -> str:
    """The base scenario's path made absolute (a relative one from the campaign file's folder);
    it must be a valid scenario file."""
    from quadcosim.core.schema.scenario import ScenarioError, load_scenario

    base = (info.context or {}).get("base") if isinstance(info.context, dict) else None
    path = Path(v).expanduser()
    if not path.is_absolute():
        path = Path(base or Path.cwd()) / path
    path = path.resolve()
    if not path.is_file():
        raise problem(f"scenario file {path} does not exist", "the path of a scenario file, relative to the campaign "
                                                                "file's folder, e.g. ../paper_disturbance.toml")
    try:
        load_scenario(path)
    except ScenarioError as exc:
        raise problem(f"{path} is not a valid scenario: " + "; ".join(exc.errors),
                      "a scenario file that `quadcosim validate` accepts") from None
    return str(path)


class CampaignSettings(SchemaModel):
    """The ``[campaign]`` table: what is flown, how often, and the limits of each run."""

    name: Name = declare(..., "Name of the campaign (its results folder is `<name>_<YYYYmmdd-HHMMSS>`)",
                     allowed=NAME_ALLOWED)
    scenario: Text = declare(..., "The base scenario file, relative to the campaign file's folder (stored absolute)",
                         allowed="the path of a valid scenario file")
    description: Text = declare("", "Free text")
    runs: Integer = integer(1, "Random draws: each is flown at every grid point by every pairing value", ge=1,
                            le=MAX_RUNS)
    seed: Integer = integer(0, "Seed of the draws: draw d of parameter k comes from numpy's generator seeded "
                               "[seed, d, k]", ge=0)
    scenario_seed: choice(SCENARIO_SEEDS) = declare("draw", "The scenario's own `seed` (sensor noise, gusts): `draw` "
                                                        "(one per draw, shared by its pairing values) or `base` "
                                                        "(the base scenario's in every run)")
    time_limit: Number = number(600.0, "Wall time a run may take before its processes are stopped (status "
                                       "`timeout`)", "s", gt=0.0, le=MAX_TIME)
    retries: Integer = integer(1, "A failed, timed-out or lost run is flown again this many times", ge=0, le=1)
    keep: choice(KEEP) = declare("failed", "Which runs keep their results folder (`runs/<run id>/`): `failed` (failed "
                                       "and timed-out ones), `all` or `none`")

    @field_validator("scenario", mode="after")
    @classmethod
    def _scenario(cls, v: str, info: ValidationInfo) -> str:
        return _base_scenario(v, info)


class Parameter(SchemaModel):
    """A ``[[parameters]]`` table: a scenario key (or zipped keys) and how it varies."""

    key: Text | None = declare(None, "The scenario key it sets, e.g. `disturbances[0].time` (or `team.size`)",
                           allowed=keypaths.KEY_ALLOWED, default_doc="required unless `keys`")
    keys: tuple[Text, ...] = declare((), "Several keys set together from one grid (`values` entries are lists, one "
                                         "value per key)", allowed="a list of scenario keys", default_doc="none",
                                     extra={"x-type": "list of strings"})
    values: tuple[Any, ...] | None = declare(None, "Grid: every value is flown (grids of several parameters: every "
                                               "combination)", allowed="a non-empty list of values", default_doc="none",
                                                   extra={"x-type": "list"})
    uniform: vector(2) | None = declare(None, "Random: uniform in [low, high]", allowed="[low, high], low <= high",
                                    default_doc="none", extra={"x-type": "[low, high]"})
    normal: vector(2) | None = declare(None, "Random: normal with this mean and standard deviation",
                                   allowed="[mean, std], std >= 0", default_doc="none", extra={"x-type": "[mean, std]"})
    clip: vector(2) | None = declare(None, "With `normal`: draws clipped to [low, high]", allowed="[low, high], low <= high",
                                 default_doc="none", extra={"x-type": "[low, high]"})
    choices: tuple[Any, ...] | None = declare(None, "Random: one of these values", alias="choice",
                                              allowed="a non-empty list of values", default_doc="none",
                                              extra={"x-type": "list"})
    weights: tuple[Number, ...] | None = declare(None, "With `choice`: relative weights, one per value (default equal)",
                                             allowed="one number >= 0 per choice, not all 0", default_doc="equal",
                                                 extra={"x-type": "list of numbers"})
    direction: choice(DIRECTIONS) | None = declare(None, "Random vector: a unit direction, uniform on the `sphere` or "
                                                     "`horizontal` (z = 0), times `magnitude`", default_doc="none")
    magnitude: Any = declare(None, "With `direction`: the vector's length, a number or [low, high] (uniform)",
                         allowed="a number >= 0, or [low, high] with 0 <= low <= high", default_doc="1",
                             extra={"x-type": "number or [low, high]"})

    @field_validator("key", mode="after")
    @classmethod
    def _key(cls, v: str | None) -> str | None:
        return None if v is None else _scenario_key(v)

    @field_validator("keys", mode="after")
    @classmethod
    def _keys(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        found = [((i,), f"{k!r} is not a scenario key", keypaths.KEY_ALLOWED) for i, k in enumerate(v) if not keypaths.is_key(k)]
        if found:
            raise problems("keys", found)
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> Parameter:
        found: list[tuple[Loc, str, str | None]] = []
        given = [k for k in KINDS if getattr(self, "choices" if k == "choice" else k) is not None]
        if (self.key is None) == (not self.keys):
            found.append((("key",), "give either key or keys" if self.key is None else "give key or keys, not both",
                          "key = \"...\" (or keys = [...] with values)"))
        if len(given) != 1:
            found.append(((given[1] if len(given) > 1 else "values",),
                          f"{'none' if not given else ', '.join(given)} given",
                          "exactly one of " + ", ".join(KINDS)))
        if self.keys and given != ["values"]:
            found.append((("keys",), "zipped keys take a grid", "values = [[v1, v2, ...], ...], one value per key"))
        found += self._kind_problems()
        if found:
            raise problems("Parameter", found)
        return self

    def _kind_problems(self) -> list[tuple[Loc, str, str | None]]:
        found: list[tuple[Loc, str, str | None]] = []
        if self.values is not None:
            if not self.values:
                found.append((("values",), "is empty", "a non-empty list of values"))
            if self.keys:
                for i, v in enumerate(self.values):
                    if not isinstance(v, (list, tuple)) or len(v) != len(self.keys):
                        found.append((("values", i), f"{v!r} is not a list of {len(self.keys)} values",
                                      f"one value per key of keys ({', '.join(self.keys)})"))
        if self.uniform is not None and not self.uniform[0] <= self.uniform[1]:
            found.append((("uniform",), f"low {self.uniform[0]!r} > high {self.uniform[1]!r}", "[low, high], low <= high"))
        if self.normal is not None and self.normal[1] < 0:
            found.append((("normal",), f"std {self.normal[1]!r} < 0", "[mean, std], std >= 0"))
        if self.clip is not None:
            if self.normal is None:
                found.append((("clip",), "is only used with normal", "leave it out, or use normal"))
            elif not self.clip[0] <= self.clip[1]:
                found.append((("clip",), f"low {self.clip[0]!r} > high {self.clip[1]!r}", "[low, high], low <= high"))
        if self.choices is not None and not self.choices:
            found.append((("choice",), "is empty", "a non-empty list of values"))
        if self.weights is not None:
            if self.choices is None:
                found.append((("weights",), "is only used with choice", "leave it out, or use choice"))
            elif len(self.weights) != len(self.choices) or any(w < 0 for w in self.weights) or not sum(self.weights) > 0:
                found.append((("weights",), f"{list(self.weights)!r} for {len(self.choices)} choice(s)",
                              "one number >= 0 per choice, not all 0"))
        if self.magnitude is not None:
            if self.direction is None:
                found.append((("magnitude",), "is only used with direction", "leave it out, or use direction"))
            elif magnitude_range(self.magnitude) is None:
                found.append((("magnitude",), f"{self.magnitude!r} is not a length",
                              "a number >= 0, or [low, high] with 0 <= low <= high"))
        return found

    def unused_keys(self) -> tuple[str, ...]:
        return ("keys",) if not self.keys else ()

    @property
    def kind(self) -> str:
        """``values``, ``uniform``, ``normal``, ``choice`` or ``direction``."""
        return next(k for k in KINDS if getattr(self, "choices" if k == "choice" else k) is not None)

    @property
    def targets(self) -> tuple[str, ...]:
        """The scenario keys it sets."""
        return (self.key,) if self.key is not None else self.keys

    def describe(self) -> str:
        """How it varies, in a few words (the report's table)."""
        if self.kind == "values":
            return f"grid of {len(self.values or ())}: " + ", ".join(_short(v) for v in self.values or ())
        if self.kind == "uniform":
            return f"uniform in [{self.uniform[0]:g}, {self.uniform[1]:g}]"  # type: ignore[index]
        if self.kind == "normal":
            clip = f", clipped to [{self.clip[0]:g}, {self.clip[1]:g}]" if self.clip else ""
            return f"normal, mean {self.normal[0]:g}, std {self.normal[1]:g}{clip}"  # type: ignore[index]
        if self.kind == "choice":
            w = f" (weights {', '.join(f'{x:g}' for x in self.weights)})" if self.weights else ""
            return "one of " + ", ".join(_short(v) for v in self.choices or ()) + w
        lo, hi = magnitude_range(self.magnitude)  # type: ignore[misc]
        mag = f"{lo:g}" if lo == hi else f"uniform in [{lo:g}, {hi:g}]"
        return f"direction uniform on the {'unit sphere' if self.direction == 'sphere' else 'horizontal circle'}, magnitude {mag}"


def magnitude_range(v: object) -> tuple[float, float] | None:
    """``magnitude`` as (low, high) [unit of the key] (None → (1, 1)); None when it is not a length."""
    if v is None:
        return 1.0, 1.0
    if is_number(v) and math.isfinite(v) and v >= 0:  # type: ignore[arg-type]
        return float(v), float(v)  # type: ignore[arg-type]
    if (isinstance(v, (list, tuple)) and len(v) == 2 and all(is_number(x) and math.isfinite(x) for x in v)
            and 0 <= v[0] <= v[1]):
        return float(v[0]), float(v[1])
    return None


def _short(v: object) -> str:
    text = repr(v) if not isinstance(v, str) else v
    return text if len(text) <= 40 else text[:37] + "..."


class Pairing(SchemaModel):
    """The ``[pairing]`` table: every draw is flown once with each value of ``key``."""

    key: Text = declare(..., "The scenario key that pairs the runs, e.g. `controller`", allowed=keypaths.KEY_ALLOWED)
    values: tuple[Any, ...] = declare(..., "Its values, in order (the paired difference is first − second)",
                                  allowed="a list of at least 2 distinct values", min_length=2,
                                      extra={"x-items": "value(s)", "x-type": "list"})

    @field_validator("key", mode="after")
    @classmethod
    def _key(cls, v: str) -> str:
        return _scenario_key(v)

    @model_validator(mode="after")
    def _distinct(self) -> Pairing:
        if len({repr(v) for v in self.values}) != len(self.values):
            raise problems("Pairing", [(("values",), f"{list(self.values)!r} repeats a value", "distinct values")])
        return self


class Metric(SchemaModel):
    """A ``[[metrics]]`` table: one number collected from every run."""

    name: Name = declare(..., "Column name in runs.parquet and the report", allowed=NAME_ALLOWED)
    path: Text = declare(..., "Where the number is in the run's file", allowed=METRIC_PATH_ALLOWED)
    source: choice(SOURCES) = declare("metrics", "`metrics` (metrics.json, the figures of merit) or `timing` "
                                             "(timing.json, machine-dependent: e.g. real_time_factor)")
    reduce: choice(REDUCERS) | None = declare(None, "How the entries a `*` matches become one number: `sum`, `mean`, "
                                                "`max` or `min` (missing entries are left out)",
                                          default_doc="required with `*`")
    better: choice(BETTER) = declare("lower", "Which way is better, for the verdict: `lower` or `higher`")
    unit: Text = declare("", "Unit, for the report's tables and figures")

    @field_validator("path", mode="after")
    @classmethod
    def _path(cls, v: str) -> str:
        if not _METRIC_PATH.fullmatch(v):
            raise problem(f"{v!r} is not a metric path", METRIC_PATH_ALLOWED)
        for k in _PLACEHOLDER.findall(v):
            if not keypaths.is_key(k):
                raise problem(f"{{{k}}} does not name a scenario key", keypaths.KEY_ALLOWED)
        return v

    @model_validator(mode="after")
    def _reduce_with_star(self) -> Metric:
        star = "*" in _PLACEHOLDER.sub("", self.path)
        if star and self.reduce is None:
            raise problems("Metric", [(("reduce",), f"path {self.path!r} has '*' but no reduce", ", ".join(REDUCERS))])
        if not star and self.reduce is not None:
            raise problems("Metric", [(("reduce",), f"path {self.path!r} has no '*' to reduce", "leave it out")])
        return self

    @property
    def placeholders(self) -> list[str]:
        """The scenario keys its path takes values from."""
        return _PLACEHOLDER.findall(self.path)


class Statistics(SchemaModel):
    """The ``[statistics]`` table of a paired campaign: the paired test and its verdict."""

    test: choice(TESTS) = declare("wilcoxon", "`wilcoxon` (Wilcoxon signed-rank test of the paired differences, scipy, "
                                          "two-sided) or `none`")
    alpha: Number = number(0.05, "Significance level of the test", gt=0.0, lt=0.5)
    confidence: Number = number(0.95, "Level of the confidence interval of the mean paired difference "
                                      "(Student t)", gt=0.5, lt=1.0)
    claim: Text = declare("", "The claim under test, in words (the report's verdict says whether it holds)")
    metrics: tuple[Name, ...] = declare((), "The metrics the claim rests on (the verdict's); others are reported "
                                            "beside them", allowed="names of [[metrics]] tables",
                                            default_doc="every metric", extra={"x-type": "list of strings"})


class Campaign(SchemaModel):
    """A whole campaign file."""

    campaign: CampaignSettings = declare(..., "What is flown, how often, with which limits")
    overrides: dict[str, Any] = declare({}, "Scenario keys set in every run", allowed=keypaths.KEY_ALLOWED,
                                    extra={"default": {}}, default_doc="`{}`")
    parameters: tuple[Parameter, ...] = declare((), "The varied keys")
    pairing: Pairing | None = declare(None, "Fly every draw with each of a key's values", default_doc="none")
    metrics: tuple[Metric, ...] = declare(..., "What to collect from every run",
                                          allowed="at least one [[metrics]] table")
    statistics: Statistics | None = declare(None, "The paired test (with `pairing`)", default_doc="none")

    @field_validator("overrides", mode="before")
    @classmethod
    def _flat_overrides(cls, v: Any) -> Any:
        if not isinstance(v, Mapping):
            return v
        flat = keypaths.flatten(v)
        found = [((k,), f"{k!r} is not a scenario key", keypaths.KEY_ALLOWED) for k in flat if not keypaths.is_key(k)]
        if found:
            raise problems("overrides", found)
        return flat

    @model_validator(mode="after")
    def _cross_checks(self) -> Campaign:
        found: list[tuple[Loc, str, str | None]] = []
        seen: dict[str, str] = {}
        for i, p in enumerate(self.parameters):
            for k in p.targets:
                if k in seen:
                    found.append((("parameters", i, "key" if p.key else "keys"), f"{k!r} is varied twice (also {seen[k]})",
                                  "each key in one parameter"))
                seen.setdefault(k, f"parameters[{i}]")
        if self.pairing is not None and self.pairing.key in seen:
            found.append((("pairing", "key"), f"{self.pairing.key!r} is also {seen[self.pairing.key]}'s key",
                          "a key no parameter varies"))
        names: set[str] = set()
        if not self.metrics:
            found.append((("metrics",), "no metrics", "at least one [[metrics]] table"))
        for i, m in enumerate(self.metrics):
            if m.name in names:
                found.append((("metrics", i, "name"), f"duplicate metric name {m.name!r}", "a name used once"))
            names.add(m.name)
        if self.statistics is not None:
            for i, name in enumerate(self.statistics.metrics):
                if name not in names:
                    found.append((("statistics", "metrics", i), f"unknown metric {name!r}", ", ".join(sorted(names))))
        if self.statistics is not None and self.statistics.test != "none":
            if self.pairing is None:
                found.append((("statistics", "test"), f"{self.statistics.test!r} is a paired test but there is no "
                              "[pairing]", "a [pairing] table, or test = 'none'"))
            elif len(self.pairing.values) != 2:
                found.append((("statistics", "test"), f"a paired test compares 2 values; pairing has "
                              f"{len(self.pairing.values)}", "pairing.values of 2, or test = 'none'"))
        if found:
            raise problems("Campaign", found)
        return self

    @property
    def name(self) -> str:
        return self.campaign.name

    @property
    def varied_keys(self) -> tuple[str, ...]:
        """Every key the campaign varies: the parameters' (in file order), then the pairing's."""
        out = [k for p in self.parameters for k in p.targets]
        return (*out, self.pairing.key) if self.pairing is not None else tuple(out)

    def test_enabled(self) -> bool:
        """Whether the report runs the paired test."""
        return self.pairing is not None and len(self.pairing.values) == 2 and (
            self.statistics is None or self.statistics.test != "none")


#: the tables of a campaign file, in the order ``scenarios/README.md`` documents them
SECTIONS: tuple[tuple[str, type[SchemaModel]], ...] = (
    ("campaign", CampaignSettings), ("parameters", Parameter), ("pairing", Pairing), ("metrics", Metric),
    ("statistics", Statistics),
)


def is_campaign_data(data: object) -> bool:
    """Whether decoded TOML is a campaign file (it has a top-level ``[campaign]`` table; a scenario
    never has one)."""
    return isinstance(data, Mapping) and "campaign" in data


def is_campaign_file(path: str | Path) -> bool:
    """Whether ``path`` reads as TOML with a top-level ``[campaign]`` table."""
    try:
        return is_campaign_data(tomllib.loads(Path(path).read_text(encoding="utf-8-sig")))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def parse_campaign(data: Mapping[str, Any], source: str = "campaign", *, base: str | Path | None = None) -> Campaign:
    """Validate decoded TOML (``base``: the folder the base scenario's path is taken from).

    Raises
    ------
    CampaignError
        Listing every problem.
    """
    if not isinstance(data, Mapping):
        raise CampaignError([f"(file): must be a table, got {type_name(data)}; allowed: a TOML document"], source)
    try:
        return Campaign.model_validate(dict(data), context={"base": None if base is None else str(base)})
    except ValidationError as exc:
        raise CampaignError(messages(exc, Campaign), source) from None


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (the runs it makes are checked by
    :func:`quadcosim.campaign.plan.make_plan`).

    Raises
    ------
    CampaignError
        Listing every problem (also for a missing or unreadable file).
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise CampaignError([f"(file): cannot read {path}: {exc.strerror}; allowed: a readable TOML file"], str(path)) from None
    except UnicodeDecodeError as exc:
        raise CampaignError([f"(file): {path} is not UTF-8 text (byte {exc.start}); allowed: a TOML file in UTF-8"],
                            str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError([f"(file): not valid TOML: {exc}; allowed: TOML 1.0 syntax"], str(path)) from None
    return parse_campaign(data, str(path), base=path.absolute().parent)


def dump_campaign(campaign: Campaign) -> str:
    """TOML text of the campaign with every default filled in (the base scenario's path absolute)."""
    return tomli_w.dumps(campaign.to_toml())


def replace_settings(campaign: Campaign, **changes: object) -> Campaign:
    """A copy of ``campaign`` with keys of its ``[campaign]`` table changed (e.g. ``runs``), validated again."""
    data = campaign.to_toml()
    data["campaign"] = {**data["campaign"], **changes}
    return parse_campaign(data, campaign.name)
