"""The architecture's import rules: the ``[tool.importlinter]`` contracts of pyproject.toml.

lint-imports checks them on the project as it is (every contract kept), and on a scratch
copy with violations added, which shows that the contracts catch them.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("autopilot", "common", "groundstation", "sim")


# A module that breaks the rule of each contract (by id): its path and its source.
VIOLATIONS: dict[str, tuple[str, str]] = {
    "world": ("sim/architecture_violation.py", "import autopilot.vehicle\n"),
    "flight-algorithms": (
        "autopilot/control/architecture_violation.py",
        "from pymavlink import mavutil\n",
    ),
    "groundstation": (
        "groundstation/architecture_violation.py",
        "from autopilot.params import registry\n",
    ),
    "mavlink": (
        "autopilot/mavlink/architecture_violation.py",
        "from autopilot.vehicle import vehicle\n",
    ),
}

CONTRACT_LINE = re.compile(r"^(?P<name>.+) (?P<status>KEPT|BROKEN)$", re.MULTILINE)


def contract_ids(project: Path) -> dict[str, str]:
    """The contracts of ``project``'s pyproject.toml: name to id."""
    config = tomllib.loads((project / "pyproject.toml").read_text())
    return {c["name"]: c["id"] for c in config["tool"]["importlinter"]["contracts"]}


def lint_imports(project: Path) -> subprocess.CompletedProcess[str]:
    """lint-imports run in ``project``, on that project's copy of the packages."""
    script = Path(sys.executable).with_name("lint-imports")
    command = str(script) if script.exists() else shutil.which("lint-imports")
    assert command, "lint-imports is not installed (the dev extra)"
    env = os.environ | {"PYTHONPATH": str(project)}
    return subprocess.run(
        [command, "--no-cache", "--no-logo"],
        cwd=project,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def broken_contracts(project: Path) -> tuple[set[str], str]:
    """The ids of the contracts lint-imports reports broken in ``project``, and its output.

    Fails unless every contract of the configuration is reported, kept or broken.
    """
    result = lint_imports(project)
    output = result.stdout + result.stderr
    ids = contract_ids(project)
    statuses = {m["name"]: m["status"] for m in CONTRACT_LINE.finditer(result.stdout)}
    assert set(statuses) == set(ids), output
    broken = {ids[name] for name, status in statuses.items() if status == "BROKEN"}
    assert (result.returncode == 0) == (not broken), output
    return broken, output


def copy_project(destination: Path) -> Path:
    """A scratch copy of the packages' Python files and of pyproject.toml."""

    def not_python(folder: str, names: list[str]) -> set[str]:
        return {
            n
            for n in names
            if n == "__pycache__" or not (n.endswith(".py") or Path(folder, n).is_dir())
        }

    for package in PACKAGES:
        shutil.copytree(ROOT / package, destination / package, ignore=not_python)
    shutil.copy2(ROOT / "pyproject.toml", destination / "pyproject.toml")
    return destination


def test_the_project_keeps_every_contract() -> None:
    assert set(contract_ids(ROOT).values()) == {"world", "flight-algorithms", "groundstation",
                                                "mavlink"}  # fmt: skip
    broken, output = broken_contracts(ROOT)
    assert not broken, output


def test_the_contracts_catch_violations_in_a_scratch_copy(tmp_path: Path) -> None:
    project = copy_project(tmp_path / "project")
    for path, source in VIOLATIONS.values():
        (project / path).write_text(source)
    broken, output = broken_contracts(project)
    assert set(VIOLATIONS) <= broken, output
    for path, _ in VIOLATIONS.values():
        module = path.removesuffix(".py").replace("/", ".")
        assert f"{module} -> " in output, output
