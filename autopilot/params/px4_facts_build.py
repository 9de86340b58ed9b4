"""Builds ``px4_facts.json``, the table of PX4's multicopter parameters, from a PX4 checkout.

Rerun it against a PX4-Autopilot source tree (a release tag) to refresh the table::

    git -C PX4-Autopilot checkout v1.16.0
    python -m autopilot.params.px4_facts_build PX4-Autopilot --version v1.16.0

It reads what PX4's own build reads for the ``px4_sitl_default`` target: the modules,
drivers and libraries that ``boards/px4/sitl/default.px4board`` enables (Kconfig ``select``
followed), their ``module.yaml`` / ``params_*.yaml`` definitions (with the actuator-output
groups they generate) and the ``PARAM_DEFINE_INT32/FLOAT`` doc comments of their C sources;
modules that only fixed-wing, VTOL, rover, boat, airship or spacecraft frames use are left
out. Defaults are then those of a SITL ``gz_x500`` quadcopter: PX4's ``param set-default``
lines in ``init.d-posix/rcS``, the airframe file (and ``rc.mc_defaults`` it sources) and
``px4-rc.simulator`` / ``px4-rc.gzsim``, applied in PX4's start-up order. Needs PyYAML
(``pip install pyyaml``); the vehicle itself only reads the JSON.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

OUTPUT = Path(__file__).with_name("px4_facts.json")
#: The SITL quadcopter whose airframe defaults the table carries.
AIRFRAME = "4001_gz_x500"
BOARD = "boards/px4/sitl/default.px4board"

#: Source folders of modules that act only on other frames (their parameters are not what
#: a multicopter's ground station or script reads), or that only test code compiles.
EXCLUDED_DIRS = (
    "src/modules/fw_",
    "src/modules/vtol_att_control",
    "src/modules/rover_",
    "src/modules/uuv_",
    "src/modules/airship_att_control",
    "src/modules/airspeed_selector",
    "src/modules/spacecraft",
    "src/modules/simulation/sensor_airspeed_sim",
    "src/lib/fw_performance_model",
    "src/lib/pure_pursuit",
    "src/lib/rover_control",
    "src/lib/controllib/controllib_test",
    "src/systemcmds/tests",
)
#: Kconfig symbols whose folders can hold modules.
_MODULE_SYMBOL = re.compile(r"^(MODULES|DRIVERS|SYSTEMCMDS|EXAMPLES)_\w+$")

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


# -- which folders the SITL build compiles --------------------------------------------------


def _kconfig_symbols(root: Path) -> tuple[dict[str, Path], dict[str, list[str]]]:
    """Folder of each module symbol, and the symbols each one selects."""
    where: dict[str, Path] = {}
    selects: dict[str, list[str]] = {}
    for kconfig in (root / "src").rglob("Kconfig"):
        current = None
        for line in kconfig.read_text(errors="replace").splitlines():
            m = re.match(r"\s*(?:menu)?config\s+(\w+)", line)
            if m:
                current = m.group(1)
                if _MODULE_SYMBOL.match(current):
                    where.setdefault(current, kconfig.parent)
                continue
            m = re.match(r"\s*select\s+(\w+)", line)
            if m and current:
                selects.setdefault(current, []).append(m.group(1))
    return where, selects


def _enabled_symbols(root: Path, selects: dict[str, list[str]]) -> set[str]:
    text = (root / BOARD).read_text()
    enabled = set(re.findall(r"^CONFIG_(\w+)=y", text, re.M))
    todo = list(enabled)
    while todo:
        for s in selects.get(todo.pop(), []):
            if s not in enabled:
                enabled.add(s)
                todo.append(s)
    return enabled


def build_dirs(root: Path) -> list[Path]:
    """Folders with parameter definitions that the SITL build compiles, in name order."""
    where, selects = _kconfig_symbols(root)
    enabled = _enabled_symbols(root, selects)
    owner = {d: s for s, d in where.items()}
    candidates = {p.parent for p in (root / "src").rglob("module*.yaml")}
    candidates |= {p.parent for p in (root / "src").rglob("params_*.yaml")}
    for pattern in ("*.c", "*.h"):
        for p in (root / "src").rglob(pattern):
            if "PARAM_DEFINE_" in p.read_text(errors="replace"):
                candidates.add(p.parent)
    chosen = []
    for d in sorted(candidates):
        rel = d.relative_to(root).as_posix()
        if any(rel.startswith(x) for x in EXCLUDED_DIRS):
            continue
        # the nearest folder that a module symbol owns decides; libraries have none
        for up in (d, *d.parents):
            if up in owner:
                if owner[up] in enabled:
                    chosen.append(d)
                break
            if up == root / "src":
                if rel.startswith("src/lib/"):
                    chosen.append(d)
                break
    return chosen


# -- C doc comments ---------------------------------------------------------------------------

_C_PARAM = re.compile(
    r"/\*\*((?:(?!\*/).)*?)\*/\s*PARAM_DEFINE_(INT32|FLOAT)\(\s*(\w+)\s*,\s*([^)]*?)\s*\)",
    re.S,
)


def _number(text: str) -> float | int:
    text = text.strip().rstrip("fF")
    value = float(text)
    return int(value) if value.is_integer() and not re.search(r"[.eE]", text) else value


def parse_c(path: Path) -> list[dict]:
    facts = []
    for comment, ptype, name, default in _C_PARAM.findall(path.read_text(errors="replace")):
        lines = [re.sub(r"^\s*\*\s?", "", line).rstrip() for line in comment.splitlines()]
        text, tags = [], []
        for line in lines:
            (tags if line.startswith("@") else text).append(line)
        paragraphs = "\n".join(text).strip().split("\n\n")
        fact = {"name": name, "type": ptype, "default": _number(default)}
        fact["short"] = " ".join(paragraphs[0].split())
        for tag in tags:
            key, _, rest = tag[1:].partition(" ")
            rest = rest.strip()
            if key in ("min", "max"):
                fact[key] = _number(rest)
            elif key in ("unit", "group"):
                fact[key] = rest
            elif key == "decimal":
                fact["decimal"] = int(rest)
            elif key == "reboot_required":
                fact["reboot_required"] = rest.lower() == "true"
            elif key == "boolean":
                fact["boolean"] = True
            elif key in ("value", "bit"):
                number, _, label = rest.partition(" ")
                fact.setdefault("values" if key == "value" else "bitmask", []).append(
                    [int(float(number)), label.strip()]
                )
        facts.append(fact)
    return facts


# -- module.yaml ------------------------------------------------------------------------------


def _load_yaml(path: Path) -> dict:
    import yaml  # PyYAML: needed by this builder only, not by the vehicle

    return yaml.safe_load(path.read_text()) or {}


def _output_function_labels(root: Path, groups: list[str]) -> list[list]:
    functions = _load_yaml(root / "src/lib/mixer_module/output_functions.yaml")
    labels = {}
    for group in ["common", *groups]:
        for name, spec in functions["functions"][group].items():
            label = name.replace("_", " ")
            if isinstance(spec, int):
                labels[spec] = label
            elif "count" not in spec:
                labels[spec["start"]] = label
            else:
                for i in range(spec["count"]):
                    labels[spec["start"] + i] = f"{label} {i + 1}"
    return [[k, v] for k, v in sorted(labels.items())]


def _actuator_output_params(root: Path, config: dict) -> dict:
    """The ``<prefix>_FUNCn/_DISn/_MINn/_MAXn/_FAILn`` and ``_REV`` definitions that PX4's
    build generates from an ``actuator_output`` section (board-timer groups left out: the
    SITL board has none)."""
    out = config.get("actuator_output")
    if not out:
        return {}
    module = config.get("module_name", "")
    params: dict = {}
    reverse_bits: dict[str, dict[int, str]] = {}
    for group in out.get("output_groups", []):
        if "generator" in group:
            continue
        prefix, count = group["param_prefix"], group["num_channels"]
        start = group.get("instance_start", 1)
        label = group["channel_label"]
        if group.get("channel_label_module_name_prefix", True):
            label = f"{module} {label}"
        common = {"num_instances": count, "instance_start": start}
        params[f"{prefix}_FUNC${{i}}"] = {
            **common,
            "description": {"short": f"{label} ${{i}} Output Function"},
            "type": "enum",
            "default": 0,
            "values": dict(_output_function_labels(root, group.get("extra_function_groups", []))),
        }
        names = {"disarmed": "DIS", "min": "MIN", "max": "MAX", "failsafe": "FAIL"}
        titles = {"disarmed": "Disarmed", "min": "Minimum", "max": "Maximum"}
        for key, spec in group.get("standard_params", {}).items():
            spec = dict(spec)
            if key == "failsafe":
                spec.update(default=-1, min=-1)
            params[f"{prefix}_{names[key]}${{i}}"] = {
                **common,
                "description": {"short": f"{label} ${{i}} {titles.get(key, 'Failsafe')} Value"},
                "type": "int32",
                **spec,
            }
        bits = reverse_bits.setdefault(prefix, {})
        for n in range(start, start + count):
            bits[n - 1] = f"{label} {n - start + 1}"
    for prefix, bits in reverse_bits.items():
        params[f"{prefix}_REV"] = {
            "description": {"short": f"Reverse Output Range for {module}"},
            "type": "bitmask",
            "default": 0,
            "bit": bits,
        }
    return params


_YAML_TYPES = {"enum": "INT32", "bitmask": "INT32", "boolean": "INT32", "int32": "INT32"}


def parse_yaml(root: Path, path: Path) -> list[dict]:
    config = _load_yaml(path)
    sections = list(config.get("parameters") or [])
    generated = _actuator_output_params(root, config)
    if generated:
        sections.append({"group": "Actuator Outputs", "definitions": generated})
    facts = []
    for section in sections:
        group = section.get("group", "")
        for pattern, entries in (section.get("definitions") or {}).items():
            for p in entries if isinstance(entries, list) else [entries]:
                count, start = p.get("num_instances", 1), p.get("instance_start", 0)
                label_start = p.get("instance_start_label", start)
                kind = p["type"]
                for i in range(count):
                    default = p.get("default", 0)
                    if isinstance(default, list):
                        default = default[i]
                    short = p["description"]["short"].replace("${i}", str(i + label_start))
                    fact = {
                        "name": pattern.replace("${i}", str(i + start)),
                        "type": _YAML_TYPES.get(kind, "FLOAT"),
                        "default": int(default) if isinstance(default, bool) else default,
                        "short": " ".join(short.split()),
                        "group": group,
                    }
                    for key in ("min", "max", "unit", "decimal", "reboot_required"):
                        if key in p:
                            fact[key] = p[key]
                    if kind == "enum":
                        fact["values"] = [[int(k), str(v)] for k, v in p["values"].items()]
                    elif kind == "bitmask":
                        fact["bitmask"] = [[int(k), str(v)] for k, v in p["bit"].items()]
                        fact.setdefault("min", 0)
                        fact.setdefault("max", (1 << (max(p["bit"]) + 1)) - 1)
                    elif kind == "boolean":
                        fact["boolean"] = True
                    facts.append(fact)
    return facts


def _yaml_files(d: Path) -> list[Path]:
    if (d / "module_sim.yaml").exists():  # pwm_out_sim's SITL variant (module_hil is HITL)
        return [d / "module_sim.yaml"]
    return sorted([*d.glob("module.yaml"), *d.glob("params_*.yaml")])


# -- the SITL quadcopter's start-up defaults --------------------------------------------------


def _set_defaults(path: Path, defaults: dict[str, float | int]) -> None:
    """Apply the ``param set-default`` lines of a start-up script to ``defaults``: those at
    its top level, and those inside ``if param compare NAME VALUE`` blocks whose test holds
    on the defaults so far; other conditional blocks are skipped, as a gz_x500 SITL start
    without environment overrides skips them."""
    depth, taken = 0, [True]
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        m = re.match(r"if param compare (\w+) (\S+)$", line)
        if m:
            depth += 1
            name, value = m.groups()
            known = re.fullmatch(r"[-+]?[0-9.eE+-]+", value) is not None
            taken.append(taken[-1] and known and defaults.get(name) == _number(value))
            continue
        if re.match(r"(if|case|for|while)\b", line):
            depth += 1
            taken.append(False)
            continue
        if re.match(r"(fi|esac|done)\b", line) and depth:
            depth -= 1
            taken.pop()
            continue
        if re.match(r"(else|elif)\b", line) and depth:
            taken[-1] = False
            continue
        if re.match(r"\.\s+\$\{R\}etc/init\.d/rc\.mc_defaults", line) and taken[-1]:
            _set_defaults(path.parents[2] / "init.d" / "rc.mc_defaults", defaults)
            continue
        m = re.match(r"param set-default (?:-s )?(\w+)\s+(\S+)$", line)
        if m and taken[-1] and m.group(1) in defaults:
            defaults[m.group(1)] = _number(m.group(2))


def apply_sitl_defaults(root: Path, facts: dict[str, dict]) -> None:
    posix = root / "ROMFS/px4fmu_common/init.d-posix"
    defaults = {n: f["default"] for n, f in facts.items()}
    for script in (
        posix / "rcS",
        posix / "airframes" / AIRFRAME,
        posix / "px4-rc.simulator",
        posix / "px4-rc.gzsim",
    ):
        _set_defaults(script, defaults)
    if "SYS_AUTOSTART" in defaults:  # rcS sets (not set-default) the airframe it started
        defaults["SYS_AUTOSTART"] = int(AIRFRAME.split("_", 1)[0])
    for name, value in defaults.items():
        fact = facts[name]
        if value != fact["default"]:
            fact["px4_default"] = fact["default"]
            fact["default"] = int(value) if fact["type"] == "INT32" else float(value)


# -- the table --------------------------------------------------------------------------------


def collect(root: Path) -> dict[str, dict]:
    facts: dict[str, dict] = {}
    for d in build_dirs(root):
        found = []
        for path in _yaml_files(d):
            found += parse_yaml(root, path)
        for path in sorted([*d.glob("*.c"), *d.glob("*.h")]):
            found += parse_c(path)
        for fact in found:
            fact["source"] = d.relative_to(root).as_posix()
            facts.setdefault(fact["name"], fact)
    return dict(sorted(facts.items()))


def _tidy(fact: dict) -> dict:
    if fact.get("boolean"):
        # PX4 gives a boolean no range; it takes 0 or 1, labelled as PX4's metadata does
        fact.setdefault("min", 0)
        fact.setdefault("max", 1)
        fact.setdefault("values", [[0, "Disabled"], [1, "Enabled"]])
    fact["default"] = int(fact["default"]) if fact["type"] == "INT32" else float(fact["default"])
    for key in ("min", "max"):
        if key in fact:
            fact[key] = int(fact[key]) if fact["type"] == "INT32" else float(fact[key])
    order = ("name", "type", "default", "min", "max", "unit", "decimal", "group", "short")
    tidy = {k: fact[k] for k in order if k in fact and fact[k] not in ("", None)}
    tidy.update({k: v for k, v in fact.items() if k not in tidy and v not in ("", None)})
    return tidy


def write_table(facts: dict[str, dict], version: str, commit: str, out: Path) -> None:
    """One parameter a line, so that a refresh reads as a diff of parameters."""
    header = {
        "source": "PX4-Autopilot",
        "version": version,
        "commit": commit,
        "target": "px4_sitl_default",
        "airframe": AIRFRAME,
        "count": len(facts),
    }
    lines = [json.dumps(_tidy(f), ensure_ascii=False) for f in facts.values()]
    body = ",\n".join(lines)
    out.write_text(
        "{" + f'"px4": {json.dumps(header)},\n"parameters": [\n{body}\n]}}\n', encoding="utf-8"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("px4_root", type=Path, help="a PX4-Autopilot source tree")
    ap.add_argument("--version", required=True, help="its release tag, e.g. v1.16.0")
    ap.add_argument("--commit", default="", help="its commit (read with git if omitted)")
    ap.add_argument("--out", type=Path, default=OUTPUT)
    args = ap.parse_args(argv)
    commit = args.commit
    if not commit:
        git = ["git", "-C", str(args.px4_root), "rev-parse", "HEAD"]
        commit = subprocess.run(git, capture_output=True, text=True).stdout.strip()
    facts = collect(args.px4_root)
    apply_sitl_defaults(args.px4_root, facts)
    write_table(facts, args.version, commit, args.out)
    print(f"{len(facts)} parameters -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
