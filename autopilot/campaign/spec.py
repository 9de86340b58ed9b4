"""A campaign's specification: a TOML file, checked whole before anything flies.

    case = "hover-wind"        # what every run flies (``autopilot.campaign.cases``)
    runs = 1000                # how many
    seed = 7                   # runs are reproducible from (seed, run index) alone
    chunk = 250                # runs one task flies at once, as one batch (optional)
    plan = "survey.plan"       # the plan-mission case's QGroundControl plan (beside the spec)
    metrics = ["rms_horizontal_error_m", "crashed"]   # what to keep (optional: all)

    [fixed]                    # the case's settings and parameters for every run
    duration_s = 20.0          # (optional: the case's defaults)

    [sample.wind_north_mps]    # one table per sampled parameter, one distribution each:
    uniform = [-4.0, 4.0]      #   uniform = [low, high], normal = [mean, std],
                               #   choice = [a, b, ...], grid = [a, b, ...]

Grid parameters are crossed: run ``i`` takes grid point ``i`` modulo their product, in the
order of their names; the others are drawn for run ``i`` alone (``sampling``). A bad spec is
refused with a ``SpecError`` whose message is one line naming the key and what was expected.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

#: The distributions a sampled parameter may take, and what each one's value is.
DISTRIBUTIONS = {
    "uniform": "[low, high] with low <= high",
    "normal": "[mean, std] with std >= 0",
    "choice": "a non-empty list of numbers",
    "grid": "a non-empty list of numbers",
}
#: Runs one task flies when the spec does not say.
DEFAULT_CHUNK = 250
MAX_RUNS = 10_000_000


class SpecError(ValueError):
    """A campaign specification that cannot run; the message is one line."""


@dataclass(frozen=True)
class Sampled:
    """One sampled parameter: its distribution (``DISTRIBUTIONS``) and its values."""

    name: str
    distribution: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class CampaignSpec:
    """A checked campaign (see the module docstring)."""

    case: str
    runs: int
    seed: int
    chunk: int
    metrics: tuple[str, ...]
    #: Settings and parameters for every run (and ``plan``: a plan-mission's .plan text).
    fixed: dict[str, float] = field(default_factory=dict)
    sampled: tuple[Sampled, ...] = ()

    @property
    def grid(self) -> tuple[Sampled, ...]:
        return tuple(s for s in self.sampled if s.distribution == "grid")

    @property
    def chunks(self) -> list[range]:
        """The runs of each task, in order."""
        return [range(a, min(a + self.chunk, self.runs)) for a in range(0, self.runs, self.chunk)]


def load_spec(path: str | Path) -> CampaignSpec:
    """The campaign in the TOML file ``path``, checked (``SpecError`` if it cannot run)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return parse_spec(raw, Path(path).parent)


def parse_spec(raw: dict, folder: Path | None = None) -> CampaignSpec:
    """A campaign from its parsed TOML table (``SpecError`` if it cannot run); a ``plan``
    path is read relative to ``folder`` (the spec's)."""
    from autopilot.campaign.cases import CASES

    known = {"case", "runs", "seed", "chunk", "metrics", "fixed", "sample", "plan"}
    for key in raw:
        if key not in known:
            raise SpecError(f"{key}: unknown key (expected one of {', '.join(sorted(known))})")
    case_name = raw.get("case")
    if case_name not in CASES:
        raise SpecError(f"case: expected one of {', '.join(sorted(CASES))}, got {case_name!r}")
    case = CASES[case_name]
    runs = _integer(raw, "runs", minimum=1, maximum=MAX_RUNS, required=True)
    seed = _integer(raw, "seed", minimum=0, maximum=2**63 - 1, default=0)
    chunk = _integer(raw, "chunk", minimum=1, maximum=100_000, default=DEFAULT_CHUNK)
    metrics = raw.get("metrics", list(case.metrics))
    if not isinstance(metrics, list) or not metrics:
        raise SpecError("metrics: expected a non-empty list of metric names")
    for m in metrics:
        if m not in case.metrics:
            raise SpecError(f"metrics: {m!r} is not a metric of {case_name} "
                            f"(expected one of {', '.join(case.metrics)})")  # fmt: skip
    fixed_raw = raw.get("fixed", {})
    if not isinstance(fixed_raw, dict):
        raise SpecError("fixed: expected a table of settings")
    fixed = {}
    for name, value in fixed_raw.items():
        if name not in case.settings and name not in case.parameters:
            known = sorted({*case.settings, *case.parameters})
            raise SpecError(f"fixed.{name}: not a setting or parameter of {case_name} "
                            f"(expected one of {', '.join(known)})")  # fmt: skip
        fixed[name] = _number(value, f"fixed.{name}")
    sample_raw = raw.get("sample", {})
    if not isinstance(sample_raw, dict):
        raise SpecError("sample: expected a table of sampled parameters")
    sampled = []
    for name in sorted(sample_raw):
        if name not in case.parameters:
            raise SpecError(f"sample.{name}: unknown parameter of {case_name} "
                            f"(expected one of {', '.join(sorted(case.parameters))})")  # fmt: skip
        if name in fixed:
            raise SpecError(f"sample.{name}: also fixed; a parameter is either fixed or sampled")
        sampled.append(_sampled(name, sample_raw[name], case.ranges.get(name)))
    for name, value in fixed.items():
        _within(f"fixed.{name}", (value,), case.ranges.get(name))
    if case.needs_plan:
        fixed["plan"] = _plan_text(raw.get("plan"), folder or Path.cwd(), case_name)
    elif "plan" in raw:
        raise SpecError(f"plan: only the plan-mission case flies a plan, not {case_name}")
    return CampaignSpec(case_name, runs, seed, chunk, tuple(metrics), fixed, tuple(sampled))


def _plan_text(name: object, folder: Path, case_name: str) -> str:
    """The ``.plan`` file's text, checked as an upload would check its items: carried in
    the spec, so that workers elsewhere need not have the file."""
    from autopilot.campaign.plan_mission import PlanRefusedError, mission_items

    if not isinstance(name, str) or not name:
        raise SpecError(f"plan: missing (the {case_name} case flies a QGroundControl .plan file)")
    path = folder / name
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(
            f"plan: cannot read {path}: {getattr(exc, 'strerror', None) or exc}"
        ) from None
    try:
        mission_items(text)
    except PlanRefusedError as exc:
        raise SpecError(f"plan: {exc}") from None
    return text


def _within(where: str, values: tuple[float, ...], bounds: tuple[float, float] | None) -> None:
    if bounds is not None and not all(bounds[0] <= v <= bounds[1] for v in values):
        raise SpecError(f"{where}: expected values within [{bounds[0]:g}, {bounds[1]:g}], "
                        f"got {list(values)}")  # fmt: skip


def _sampled(name: str, table: object, bounds: tuple[float, float] | None = None) -> Sampled:
    key = f"sample.{name}"
    if not isinstance(table, dict) or len(table) != 1:
        raise SpecError(f"{key}: expected one distribution of {', '.join(DISTRIBUTIONS)}")
    ((distribution, value),) = table.items()
    if distribution not in DISTRIBUTIONS:
        raise SpecError(f"{key}: unknown distribution {distribution!r} "
                        f"(expected one of {', '.join(DISTRIBUTIONS)})")  # fmt: skip
    where = f"{key}.{distribution}"
    if not isinstance(value, list) or not value:
        raise SpecError(f"{where}: expected {DISTRIBUTIONS[distribution]}")
    values = tuple(_number(v, where) for v in value)
    if distribution in ("uniform", "normal") and len(values) != 2:
        raise SpecError(f"{where}: expected {DISTRIBUTIONS[distribution]}")
    if distribution == "uniform" and values[0] > values[1]:
        raise SpecError(f"{where}: expected {DISTRIBUTIONS[distribution]}")
    if distribution == "normal" and values[1] < 0:
        raise SpecError(f"{where}: expected {DISTRIBUTIONS[distribution]}")
    # A normal's draws are unbounded: its mean at least must lie within the range.
    _within(where, values[:1] if distribution == "normal" else values, bounds)
    return Sampled(name, distribution, values)


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SpecError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _integer(
    raw: dict, key: str, minimum: int, maximum: int, default: int | None = None,
    required: bool = False,
) -> int:  # fmt: skip
    if key not in raw:
        if required:
            raise SpecError(f"{key}: missing (expected an integer of at least {minimum})")
        return default
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise SpecError(f"{key}: expected an integer from {minimum} to {maximum}, got {value!r}")
    return value
