"""Parameter files: one ``NAME VALUE`` per line with ``#`` comments (MAVProxy's format), and
QGroundControl's tab-separated ``sysid compid NAME VALUE type`` lines on reading.

The vehicle's registry and the ground station both read and write these files, so the
format lives here, on neither side.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class ParamError(ValueError):
    """A parameter name, value or file that is refused."""


def format_value(value: float | int) -> str:
    """Shortest text that reads back to the same float32-representable value."""
    return str(value) if isinstance(value, int) else repr(float(value))


def read_param_file(path: str | Path) -> dict[str, float]:
    """Name -> value from a MAVProxy (``NAME VALUE``) or QGC (5 columns) parameter file."""
    values: dict[str, float] = {}
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ParamError(f"cannot read parameter file {path}: {exc.strerror}") from None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) == 2:
            name, value = fields
        elif len(fields) == 5:
            name, value = fields[2], fields[3]
        else:
            raise ParamError(f"{path}:{lineno}: expected 'NAME VALUE', got {raw!r}")
        try:
            values[name] = float(value)
        except ValueError:
            raise ParamError(f"{path}:{lineno}: {name}: not a number: {value!r}") from None
    return values


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a crash leaves either the old or the new file."""
    write_bytes_atomic(path, text.encode())


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash leaves either the old or the new file
    (temporary file, readable by its owner only, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
