"""Save and load trained ANFIS: versioned JSON (the package's own format) and MATLAB ``.fis`` text.

JSON (``format = "quadcosim-anfis"``, ``format_version = 1``) holds the parameters, the input and
output names and units, the data ranges, the training history (RMSE per epoch, step sizes,
settings), the seed and free-form provenance. The ``.fis`` export is MATLAB's text format as
``writefis`` writes a Sugeno system from ``anfis``: ``[System]``, ``[Input1]``, ``[Input2]``,
``[Output1]`` (one ``'linear'`` MF ``[p q r]`` per rule) and ``[Rules]`` (``i j, k (1) : 1``).
Numbers are written with Python's shortest round-trip repr (up to 17 significant digits, more
than MATLAB's default) so that a round trip is exact; ``readfis`` reads any precision.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadcosim.controller.laws.anfis import AnfisModel

FORMAT_NAME = "quadcosim-anfis"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class FisFile:
    """A trained ANFIS with what is needed to use and trust it.

    Attributes
    ----------
    model : AnfisModel
    name : str
        System name (e.g. ``"roll"``).
    input_names : (str, str)
    input_units : (str, str)
    output_name : str
    output_unit : str
    input_ranges : ndarray (2, 2)
        [[lo, hi], [lo, hi]] of the training data per input [input units].
    output_range : (float, float)
        Range of the training targets [output units].
    training : dict
        ``train_rmse``, ``check_rmse`` (lists per epoch), ``step_sizes`` and the settings.
    seed : int or None
    provenance : dict
        Free-form: what produced the data (scenario file, teacher controller, package version).
    """

    model: AnfisModel
    name: str = "anfis"
    input_names: tuple[str, str] = ("input1", "input2")
    input_units: tuple[str, str] = ("", "")
    output_name: str = "output"
    output_unit: str = ""
    input_ranges: np.ndarray = field(default_factory=lambda: np.array([[-1.0, 1.0], [-1.0, 1.0]]))
    output_range: tuple[float, float] = (-1.0, 1.0)
    training: Mapping = field(default_factory=dict)
    seed: int | None = None
    provenance: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        ranges = np.asarray(self.input_ranges, dtype=float)
        if ranges.shape != (2, 2) or not np.all(np.isfinite(ranges)) or np.any(ranges[:, 1] < ranges[:, 0]):
            raise ValueError(f"FisFile.input_ranges must be [[lo, hi], [lo, hi]] with lo ≤ hi, got {ranges.tolist()}")
        object.__setattr__(self, "input_ranges", ranges)
        lo, hi = (float(v) for v in self.output_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"FisFile.output_range must be (lo, hi) with lo ≤ hi, got {self.output_range!r}")
        object.__setattr__(self, "output_range", (lo, hi))
        for attr in ("input_names", "input_units"):
            value = tuple(str(v) for v in getattr(self, attr))
            if len(value) != 2:
                raise ValueError(f"FisFile.{attr} must hold two strings, got {value!r}")
            object.__setattr__(self, attr, value)
        for text in (self.name, *self.input_names, self.output_name):
            if "'" in text or "\n" in text:
                raise ValueError(f"names may not contain quotes or newlines (MATLAB .fis): {text!r}")


# ------------------------------------------------------------------------------------------ JSON


def to_dict(fis: FisFile) -> dict:
    """The JSON document of ``fis`` (plain lists and numbers)."""
    m = fis.model
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "name": fis.name,
        "type": "sugeno-first-order",
        "rule_order": "k = i*n + j (input 1 MF i slowest, input 2 MF j fastest)",
        "inputs": [
            {"name": fis.input_names[i], "unit": fis.input_units[i], "range": [float(v) for v in fis.input_ranges[i]]}
            for i in range(2)
        ],
        "output": {"name": fis.output_name, "unit": fis.output_unit, "range": list(fis.output_range)},
        "n_mf": m.n_mf,
        "mf_type": "gbellmf",
        "premise": {
            "about": "per input, per MF: [a, b, c] of 1/(1+|(x-c)/a|^(2b))",
            "values": m.premise.tolist(),
        },
        "consequent": {"about": "per rule k: [p, q, r] of f = p*x1 + q*x2 + r", "values": m.consequent.tolist()},
        "training": _jsonable(dict(fis.training)),
        "seed": fis.seed,
        "provenance": _jsonable(dict(fis.provenance)),
    }


def from_dict(doc: Mapping) -> FisFile:
    """Inverse of :func:`to_dict`; ValueError naming the field on a malformed document."""
    if not isinstance(doc, Mapping):
        raise ValueError("ANFIS JSON: the document must be an object")
    if doc.get("format") != FORMAT_NAME:
        raise ValueError(f"ANFIS JSON: field 'format' must be {FORMAT_NAME!r}, got {doc.get('format')!r}")
    version = doc.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"ANFIS JSON: unsupported 'format_version' {version!r}; this reader knows {FORMAT_VERSION}")
    try:
        inputs = doc["inputs"]
        output = doc["output"]
        premise = np.asarray(doc["premise"]["values"], dtype=float)
        consequent = np.asarray(doc["consequent"]["values"], dtype=float)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"ANFIS JSON: missing or malformed field {exc}") from exc
    if len(inputs) != 2:
        raise ValueError(f"ANFIS JSON: field 'inputs' must list 2 inputs, got {len(inputs)}")
    return FisFile(
        model=AnfisModel(premise, consequent),
        name=str(doc.get("name", "anfis")),
        input_names=(str(inputs[0]["name"]), str(inputs[1]["name"])),
        input_units=(str(inputs[0].get("unit", "")), str(inputs[1].get("unit", ""))),
        output_name=str(output["name"]),
        output_unit=str(output.get("unit", "")),
        input_ranges=np.array([inputs[0]["range"], inputs[1]["range"]], dtype=float),
        output_range=tuple(output["range"]),
        training=dict(doc.get("training") or {}),
        seed=doc.get("seed"),
        provenance=dict(doc.get("provenance") or {}),
    )


def save_json(fis: FisFile, path: str | Path) -> Path:
    """Write ``fis`` as JSON to ``path`` (stable key order, one value per line for readable diffs)."""
    path = Path(path)
    path.write_text(json.dumps(to_dict(fis), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return path


def load_json(path: str | Path) -> FisFile:
    """Read a file written by :func:`save_json`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    try:
        return from_dict(doc)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def _jsonable(value):
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    return value


# ---------------------------------------------------------------------------------- MATLAB .fis


def _num(v: float) -> str:
    v = float(v)
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def _vec(values: Sequence[float]) -> str:
    return "[" + " ".join(_num(v) for v in values) + "]"


def to_fis_text(fis: FisFile) -> str:
    """MATLAB ``.fis`` text of ``fis`` (Sugeno, prod/probor/prod/sum/wtaver, as ``anfis`` makes it)."""
    m = fis.model
    n = m.n_mf
    lines = [
        "[System]",
        f"Name='{fis.name}'",
        "Type='sugeno'",
        "Version=2.0",
        "NumInputs=2",
        "NumOutputs=1",
        f"NumRules={m.n_rules}",
        "AndMethod='prod'",
        "OrMethod='probor'",
        "ImpMethod='prod'",
        "AggMethod='sum'",
        "DefuzzMethod='wtaver'",
    ]
    for i in range(2):
        lines += [
            "",
            f"[Input{i + 1}]",
            f"Name='{fis.input_names[i]}'",
            f"Range={_vec(fis.input_ranges[i])}",
            f"NumMFs={n}",
        ]
        lines += [f"MF{j + 1}='in{i + 1}mf{j + 1}':'gbellmf',{_vec(m.premise[i, j])}" for j in range(n)]
    lines += ["", "[Output1]", f"Name='{fis.output_name}'", f"Range={_vec(fis.output_range)}", f"NumMFs={m.n_rules}"]
    lines += [f"MF{k + 1}='out1mf{k + 1}':'linear',{_vec(m.consequent[k])}" for k in range(m.n_rules)]
    lines += ["", "[Rules]"]
    lines += [f"{k // n + 1} {k % n + 1}, {k + 1} (1) : 1" for k in range(m.n_rules)]
    return "\n".join(lines) + "\n"


def save_fis(fis: FisFile, path: str | Path) -> Path:
    """Write the MATLAB ``.fis`` text of ``fis`` to ``path``."""
    path = Path(path)
    path.write_text(to_fis_text(fis), encoding="utf-8")
    return path


_SECTION = re.compile(r"^\[(\w+)\]\s*$")
_MF = re.compile(r"^MF(\d+)\s*=\s*'([^']*)'\s*:\s*'(\w+)'\s*,\s*\[([^\]]*)\]\s*$")
_RULE = re.compile(r"^([-\d\s]+),\s*([-\d\s]+)\(\s*([-+\d.eE]+)\s*\)\s*:\s*(\d)\s*$")


def _parse_vec(text: str, where: str) -> list[float]:
    try:
        return [float(t) for t in text.replace(",", " ").split()]
    except ValueError as exc:
        raise ValueError(f".fis {where}: bad number list [{text}]") from exc


def parse_fis_text(text: str) -> FisFile:
    """Read MATLAB ``.fis`` text of a two-input, grid-partition, gbell / linear Sugeno system.

    Rules may come in any order; each of the n² (MF of input 1, MF of input 2) pairs must appear once
    with weight 1 and connective 1 (AND), as ``anfis`` requires. ValueError names what is wrong.
    """
    sections: dict[str, dict] = {}
    current = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("%") or line.startswith("#"):
            continue
        sec = _SECTION.match(line)
        if sec:
            current = sec.group(1)
            sections[current] = {"keys": {}, "mfs": {}, "rules": []}
            continue
        if current is None:
            raise ValueError(f".fis line {lineno}: text before the first [Section]: {line!r}")
        body = sections[current]
        if current == "Rules":
            body["rules"].append((lineno, line))
            continue
        mf = _MF.match(line)
        if mf:
            body["mfs"][int(mf.group(1))] = (mf.group(2), mf.group(3), _parse_vec(mf.group(4), f"line {lineno}"))
            continue
        if "=" not in line:
            raise ValueError(f".fis line {lineno}: expected key=value, got {line!r}")
        key, value = line.split("=", 1)
        body["keys"][key.strip()] = value.strip()

    def need(section: str, key: str) -> str:
        if section not in sections:
            raise ValueError(f".fis: missing section [{section}]")
        if key not in sections[section]["keys"]:
            raise ValueError(f".fis [{section}]: missing key {key}")
        return sections[section]["keys"][key]

    def unquote(v: str) -> str:
        return v[1:-1] if len(v) >= 2 and v[0] == v[-1] == "'" else v

    if unquote(need("System", "Type")).lower() != "sugeno":
        raise ValueError(".fis [System]: Type must be 'sugeno' for an ANFIS")
    if int(need("System", "NumInputs")) != 2 or int(need("System", "NumOutputs")) != 1:
        raise ValueError(".fis [System]: this reader takes NumInputs=2, NumOutputs=1")
    for key, want in (("AndMethod", "prod"), ("DefuzzMethod", "wtaver")):
        got = unquote(need("System", key))
        if got != want:
            raise ValueError(f".fis [System]: {key} must be '{want}' for an ANFIS, got '{got}'")
    n_rules = int(need("System", "NumRules"))

    premise = []
    names, ranges = [], []
    for i in (1, 2):
        sec = f"Input{i}"
        n = int(need(sec, "NumMFs"))
        mfs = sections[sec]["mfs"]
        if sorted(mfs) != list(range(1, n + 1)):
            raise ValueError(f".fis [{sec}]: expected MF1..MF{n}, got {sorted(mfs)}")
        rows = []
        for j in range(1, n + 1):
            _label, kind, params = mfs[j]
            if kind != "gbellmf" or len(params) != 3:
                raise ValueError(f".fis [{sec}] MF{j}: expected 'gbellmf',[a b c], got '{kind}' with {len(params)} values")
            rows.append(params)
        premise.append(rows)
        names.append(unquote(need(sec, "Name")))
        ranges.append(_parse_vec(need(sec, "Range").strip("[]"), f"[{sec}] Range"))
    if len(premise[0]) != len(premise[1]):
        raise ValueError(".fis: both inputs must have the same number of MFs")
    n = len(premise[0])
    if n_rules != n * n:
        raise ValueError(f".fis [System]: NumRules={n_rules}, but a grid of {n}×{n} MFs has {n * n}")

    out_mfs = sections.get("Output1", {}).get("mfs", {})
    if sorted(out_mfs) != list(range(1, n_rules + 1)):
        raise ValueError(f".fis [Output1]: expected MF1..MF{n_rules}, got {sorted(out_mfs)}")
    outputs = {}
    for k, (_label, kind, params) in out_mfs.items():
        if kind != "linear" or len(params) != 3:
            raise ValueError(f".fis [Output1] MF{k}: expected 'linear',[p q r], got '{kind}' with {len(params)} values")
        outputs[k] = params

    consequent = np.full((n_rules, 3), np.nan)
    for lineno, line in sections.get("Rules", {}).get("rules", []):
        rule = _RULE.match(line)
        if not rule:
            raise ValueError(f".fis line {lineno}: rule not of the form 'i j, k (w) : c': {line!r}")
        ante = [int(t) for t in rule.group(1).split()]
        cons = [int(t) for t in rule.group(2).split()]
        if len(ante) != 2 or len(cons) != 1 or not all(1 <= a <= n for a in ante) or cons[0] not in outputs:
            raise ValueError(f".fis line {lineno}: rule indices out of range: {line!r}")
        if float(rule.group(3)) != 1.0 or rule.group(4) != "1":
            raise ValueError(f".fis line {lineno}: ANFIS rules have weight 1 and the AND connective (1)")
        k = (ante[0] - 1) * n + (ante[1] - 1)
        if not np.isnan(consequent[k, 0]):
            raise ValueError(f".fis line {lineno}: a second rule for antecedent {ante}")
        consequent[k] = outputs[cons[0]]
    if np.isnan(consequent).any():
        raise ValueError(f".fis [Rules]: every one of the {n_rules} antecedent pairs needs exactly one rule")

    out_range = _parse_vec(need("Output1", "Range").strip("[]"), "[Output1] Range")
    return FisFile(
        model=AnfisModel(np.array(premise), consequent),
        name=unquote(need("System", "Name")),
        input_names=(names[0], names[1]),
        output_name=unquote(need("Output1", "Name")),
        input_ranges=np.array(ranges),
        output_range=(out_range[0], out_range[1]),
    )


def load_fis(path: str | Path) -> FisFile:
    """Read a MATLAB ``.fis`` file (see :func:`parse_fis_text`)."""
    path = Path(path)
    try:
        return parse_fis_text(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
