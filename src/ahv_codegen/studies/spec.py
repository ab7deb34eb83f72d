"""What a campaign runs (CampaignSpec), from keyword arguments, flags or a campaign TOML file,
each value checked as the scenario key it sets; an error names the flag or the file's key."""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import tomli_w

from ..core import scenario as scenarios
from ..core.errors import InputError, cut, shown
from ..derive.models import load as load_definition
from .points import RunSpec, corner_signs, sample_signs

KEYS = ("scenario", "model", "delta", "controller", "t_switch", "t_final", "corners", "samples",
        "seed")
MAX_SAMPLES = 10**7
#: The most uncertain parameters whose sign corners are run: 2^12 = 4096 runs per Delta (the AHV
#: has 6, 64 corners); beyond, the box is sampled.
MAX_CORNER_PARAMS = 12


class CampaignError(InputError):
    """A bad campaign definition, flag or output folder: the message names it (exit 2)."""



@dataclass(frozen=True)
class CampaignSpec:
    """What to run. Build it with CampaignSpec.create (validates) or from_toml."""

    scenario: Mapping[str, Any]  # the resolved base scenario (t_final applied)
    deltas: tuple[float, ...]
    controllers: tuple[str, ...]
    t_switches: tuple[float, ...]
    corners: bool = False
    samples: int = 0
    seed: int = 0

    @classmethod
    def create(cls, *, scenario: str | Path | Mapping[str, Any] = "paper", model: str | None = None,
               delta: float | Sequence[float] | None = None,
               controller: str | Sequence[str] | None = None,
               t_switch: float | Sequence[float] | None = None, t_final: float | None = None,
               corners: bool = False, samples: int = 0, seed: int = 0,
               where: Callable[[str], str] | None = None) -> CampaignSpec:
        """Validate and resolve; defaults (delta, controller, t_switch) come from the scenario.
        where(key) names a key in error messages (default: the key itself)."""
        raw = {"scenario": scenario, "model": model, "delta": delta, "controller": controller,
               "t_switch": t_switch, "t_final": t_final, "corners": corners, "samples": samples,
               "seed": seed}
        raw = {k: (str(v) if isinstance(v, Path) else v) for k, v in raw.items() if v is not None}
        where = where or _plain
        return _resolve(_normalise(raw, where), where)

    @classmethod
    def from_toml(cls, path: str | Path) -> CampaignSpec:
        return _resolve(*_read_campaign_file(Path(path)))

    @property
    def n_params(self) -> int:
        """Uncertain parameters of the scenario's model: the corners are 2^n_params."""
        return load_definition(self.scenario["model"]).n_params

    @property
    def points(self) -> list[tuple[str, int, tuple[float, ...]]]:
        n = self.n_params
        corners = [("corner", c, corner_signs(c, n)) for c in range(2 ** n)] if self.corners \
            else []
        return corners + [("sample", j, sample_signs(self.seed, j, n))
                          for j in range(self.samples)]

    def runs(self) -> list[RunSpec]:
        """Every run, in index order (deltas x controllers x t_switches x points)."""
        product = itertools.product(self.deltas, self.controllers, self.t_switches, self.points)
        return [RunSpec(k, kind, point, d, c, t, signs, self.scenario)
                for k, (d, c, t, (kind, point, signs)) in enumerate(product)]

    def __len__(self) -> int:
        n_points = (2 ** self.n_params if self.corners else 0) + self.samples
        return len(self.deltas) * len(self.controllers) * len(self.t_switches) * n_points

    def definition(self) -> dict[str, Any]:
        """The resolved definition (campaign.toml): load it back with from_toml."""
        return {"delta": list(self.deltas), "controller": list(self.controllers),
                "t_switch": list(self.t_switches), "t_final": self.scenario["t_final"],
                "corners": self.corners, "samples": self.samples, "seed": self.seed,
                "scenario": copy.deepcopy(dict(self.scenario))}

    def toml(self) -> str:
        return ("# The resolved definition of this campaign (python -m ahv_codegen.campaign).\n"
                "# Resuming into this folder needs the same definition; rerun it with\n"
                "# --campaign <this file>. [scenario] is the resolved base scenario.\n"
                + tomli_w.dumps(self.definition()))


# --------------------------------------------------------------------------- validation

def _plain(key: str) -> str:
    return key


def _listed(value: Any, key: str, where: Callable[[str], str]) -> list[Any]:
    items = value if isinstance(value, (list, tuple)) else [value]
    if not items:
        raise CampaignError(f"{where(key)}: an empty list; give at least one value")
    return list(items)


def _check_scenario_key(key: str, piece: dict[str, Any], where: Callable[[str], str]) -> Any:
    try:
        clean = scenarios.validate(piece)
    except scenarios.ScenarioError as exc:
        raise CampaignError(f"{where(key)}: {exc}") from None
    value = next(iter(clean.values()))
    return next(iter(value.values())) if isinstance(value, dict) else value


def _no_duplicates(values: list[Any], key: str, where: Callable[[str], str]) -> tuple[Any, ...]:
    for i, v in enumerate(values):
        if v in values[:i]:
            raise CampaignError(f"{where(key)}: {shown(v)} is given twice")
    return tuple(values)


def _integer(value: Any, key: str, where: Callable[[str], str], lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CampaignError(f"{where(key)}: got {shown(value)}; expected an integer in "
                            f"[{lo}, {hi}]")
    return value


#: The list keys, each value checked as the scenario key it sets.
_LIST_KEYS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "delta": lambda v: {"uncertainty": {"delta": v}},
    "controller": lambda v: {"controller": v},
    "t_switch": lambda v: {"uncertainty": {"t_switch": v}},
}


def _normalise(raw: Mapping[str, Any], where: Callable[[str], str]) -> dict[str, Any]:
    """Check each key given (types, ranges, duplicates); cross-key checks come in _resolve."""
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in KEYS:
            raise CampaignError(f"{where(cut(key))}: unknown key; allowed: {', '.join(KEYS)}")
        if key == "scenario":
            if not isinstance(value, (str, dict)) or (isinstance(value, str) and not value.strip()):
                raise CampaignError(f"{where(key)}: got {type(value).__name__} {shown(value)}; "
                                    "expected a builtin scenario name, a .toml file or a "
                                    "[scenario] table")
            out[key] = value
        elif key in _LIST_KEYS:
            checked = [_check_scenario_key(key, _LIST_KEYS[key](v), where)
                       for v in _listed(value, key, where)]
            out[key] = _no_duplicates(checked, key, where)
        elif key in ("t_final", "model"):
            out[key] = _check_scenario_key(key, {key: value}, where)
        elif key == "corners":
            if not isinstance(value, bool):
                raise CampaignError(f"{where(key)}: got {shown(value)}; expected true or false")
            out[key] = value
        elif key == "samples":
            out[key] = _integer(value, key, where, 0, MAX_SAMPLES)
        elif key == "seed":
            out[key] = _integer(value, key, where, 0, 2**63 - 1)
    return out


def too_many_corners(s: dict[str, Any]) -> str:
    """Why the sign corners of s's model are not run (a campaign's --corners, a margin's every
    bisection step and trim ceiling): more than 2^MAX_CORNER_PARAMS; "" when they are not."""
    model = scenarios.model_of(s)
    n = model.n_params
    if n <= MAX_CORNER_PARAMS:
        return ""
    return (f"model {model.name!r} has {n} uncertain parameters: its 2^{n} = {2 ** n} sign "
            f"corners are more than {2 ** MAX_CORNER_PARAMS} (2^{MAX_CORNER_PARAMS}); sample the "
            "box with --samples N instead")


def _resolve(values: Mapping[str, Any], where: Callable[[str], str]) -> CampaignSpec:
    """The CampaignSpec of normalised values: the base scenario, defaults, cross-key checks."""
    source = values.get("scenario", "paper")
    extra = {key: values[key] for key in ("t_final", "model") if key in values}
    try:
        if isinstance(source, dict):
            base = scenarios.load("paper", {**source, **extra})
        else:
            base = scenarios.load(source, extra)
    except scenarios.ScenarioError as exc:
        text = str(exc).removeprefix("--scenario: ")
        raise CampaignError(f"{where('scenario')}: {text}") from None
    refusal = too_many_corners(base) if values.get("corners") else ""
    if refusal:
        raise CampaignError(f"{where('corners')}: {refusal}")
    unc = base["uncertainty"]
    spec = CampaignSpec(scenario=base,
                        deltas=tuple(values.get("delta", (unc["delta"],))),
                        controllers=tuple(values.get("controller", (base["controller"],))),
                        t_switches=tuple(values.get("t_switch", (unc["t_switch"],))),
                        corners=values.get("corners", False), samples=values.get("samples", 0),
                        seed=values.get("seed", 0))
    for t in spec.t_switches:
        if t >= base["t_final"]:
            raise CampaignError(f"{where('t_switch')}: {t!r} is not below t_final "
                                f"{base['t_final']!r}: the uncertainty would never switch on")
    if not spec.corners and not spec.samples:
        raise CampaignError(f"{where('corners')}: nothing to run: ask for the sign corners "
                            "(--corners, corners = true) and/or random samples (--samples N)")
    return spec


def _read_campaign_file(path: Path) -> tuple[dict[str, Any], Callable[[str], str]]:
    """The normalised values of a campaign TOML file and the namer of its keys."""
    def where(key: str) -> str:
        return f"--campaign {path}: {key}"

    data = scenarios.read_toml(path, "--campaign", CampaignError, where=f"--campaign {path}")
    values = _normalise(data, where)
    source = values.get("scenario")
    if isinstance(source, str) and source not in scenarios.builtin_names():
        if not Path(source).is_absolute():  # a path in the file is relative to the file
            values["scenario"] = str(path.parent / source)
    return values, where



_FLAG_KEYS = {"scenario": "scenario", "model": "model", "corners": "corners", "samples": "samples", "seed": "seed",
              "delta": "delta", "controller": "controller", "t_switch": "t_switch",
              "t_final": "t_final"}


def spec_from_args(args: Any) -> CampaignSpec:
    """The campaign of the flags over the --campaign file; errors name the flag or the key."""
    file_values, file_where = (_read_campaign_file(args.campaign) if args.campaign
                               else ({}, _plain))
    flags = {key: getattr(args, attr) for attr, key in _FLAG_KEYS.items()
             if getattr(args, attr) is not None}

    def flag_where(key: str) -> str:
        return "--" + key.replace("_", "-")

    values = {**file_values, **_normalise(flags, flag_where)}

    def where(key: str) -> str:
        if key in flags or not args.campaign:
            return flag_where(key)
        return file_where(key)

    return _resolve(values, where)

