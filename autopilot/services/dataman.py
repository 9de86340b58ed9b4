"""The plans kept on disk between runs, as PX4's dataman keeps them: the mission, geofence
and rally points of one vehicle, in one file beside its parameter file.

The file is JSON (NaN written as ``NaN``, as Python's ``json`` reads and writes it): a
format tag and, per MAVLink mission type, the plan's items, each as its MISSION_ITEM_INT
fields in ``MissionItem`` order (seq, frame, command, current, autocontinue, param1..4,
x, y, z). It is rewritten atomically (``common.param_file.write_text_atomic``) after every
change of a plan, so a process killed at any moment leaves the previous file or the new
one. At start the plans are read back unchanged. A file that cannot be read or parsed, or
that holds a plan the vehicle would have refused on upload, is ignored whole: the vehicle
starts with empty plans and says so in one line on stderr, and the file is left as it is
until the next change of a plan rewrites it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from autopilot.services.mission_check import check_plan
from autopilot.services.mission_store import MissionItem, MissionStore, unsendable
from common.param_file import write_text_atomic

FORMAT = "pida-sitl plans 1"
SUFFIX = ".dataman"
_INT_FIELDS = (0, 1, 2, 3, 4, 9, 10)  # seq, frame, command, current, autocontinue, x, y
_FIELD_COUNT = 12


class CorruptPlansError(ValueError):
    """A plans file whose content cannot be taken."""


def plans_file_for(params_file: Path) -> Path:
    """Where the vehicle whose parameters are in ``params_file`` keeps its plans: beside
    it, with the suffix ``.dataman`` in place of the parameter file's."""
    params_file = Path(params_file)
    if params_file.suffix == SUFFIX:
        return params_file.with_name(params_file.name + SUFFIX)
    return params_file.with_suffix(SUFFIX)


def _item_fields(item: MissionItem) -> list:
    return [
        item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1,
        item.param2, item.param3, item.param4, item.x, item.y, item.z,
    ]  # fmt: skip


def _item(fields: object, seq: int, mission_type: int) -> MissionItem:
    if not isinstance(fields, list) or len(fields) != _FIELD_COUNT:
        raise CorruptPlansError(f"plan {mission_type} item {seq}: not {_FIELD_COUNT} fields")
    for k, value in enumerate(fields):
        want = int if k in _INT_FIELDS else (int, float)
        if isinstance(value, bool) or not isinstance(value, want):
            raise CorruptPlansError(f"plan {mission_type} item {seq}: field {k + 1} is {value!r}")
    if fields[0] != seq:
        raise CorruptPlansError(f"plan {mission_type} item {seq}: numbered {fields[0]}")
    ints = [int(v) for v in fields[:5]]
    params = [float(v) for v in fields[5:9]]
    item = MissionItem(*ints, *params, fields[9], fields[10], float(fields[11]), mission_type)
    rejection = unsendable(item)
    if rejection is not None:
        raise CorruptPlansError(f"plan {mission_type} {rejection.reason}")
    return item


def decode_plans(text: str, types: list[int]) -> dict[int, list[MissionItem]]:
    """The plans (mission type -> items) in ``text``, each passing the checks of an upload;
    ``CorruptPlansError`` if any does not."""
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise CorruptPlansError(f"not JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CorruptPlansError(f"not a {FORMAT!r} file")
    plans = data.get("plans")
    if not isinstance(plans, dict) or sorted(plans) != sorted(str(t) for t in types):
        raise CorruptPlansError(f"expected plans {types}")
    out: dict[int, list[MissionItem]] = {}
    for mission_type in types:
        raw = plans[str(mission_type)]
        if not isinstance(raw, list):
            raise CorruptPlansError(f"plan {mission_type} is not a list")
        items = [_item(fields, seq, mission_type) for seq, fields in enumerate(raw)]
        rejection = check_plan(items, mission_type)
        if rejection is not None:
            raise CorruptPlansError(f"plan {mission_type} {rejection.reason}")
        out[mission_type] = items
    return out


def encode_plans(store: MissionStore) -> str:
    """The file's text for the plans in ``store``: one line per item."""
    blocks = []
    for mission_type in sorted(store.plans):
        lines = [json.dumps(_item_fields(i)) for i in store.items(mission_type)]
        body = "[\n" + ",\n".join(lines) + "\n]" if lines else "[]"
        blocks.append(f'"{mission_type}": {body}')
    return f'{{"format": "{FORMAT}", "plans": {{\n' + ",\n".join(blocks) + "\n}}\n"


class PlanFile:
    """The plans of one vehicle kept in ``path`` (see module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def load(self, store: MissionStore) -> bool:
        """Put the file's plans into ``store`` (as if uploaded: their versions move on);
        False, with ``store`` left as it is, when there is no file or it is corrupt."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return False
        except (OSError, UnicodeDecodeError) as exc:
            return self._refuse(getattr(exc, "strerror", None) or str(exc))
        try:
            plans = decode_plans(text, sorted(store.plans))
        except CorruptPlansError as exc:
            return self._refuse(str(exc))
        for mission_type, items in plans.items():
            store.replace(mission_type, items)
        return True

    def _refuse(self, why: str) -> bool:
        print(
            f"pida-sitl: plans file {self.path} not loaded ({why}); starting with empty plans",
            file=sys.stderr,
        )
        return False

    def save(self, store: MissionStore) -> None:
        """Write the plans in ``store`` atomically (``OSError`` if the file cannot be
        written; the previous one is then kept)."""
        write_text_atomic(self.path, encode_plans(store))
