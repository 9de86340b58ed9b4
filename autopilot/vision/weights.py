"""The shipped weight files: where they are, how they are written and checked on loading.

A weight file is a ``torch.save`` of ``{"format": ..., "config": {...}, "state_dict": ...,
"meta": {...}}``. :func:`load_weights` raises :class:`WeightsError` with a message that
names the file and the command that writes it when the file is missing, unreadable, of
another kind, or does not fit the model.
"""

from __future__ import annotations

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DETECTOR_FILE = WEIGHTS_DIR / "detector.pt"
STEREO_FILE = WEIGHTS_DIR / "stereo.pt"
FORMATS = {"detector": "pida-detector-v1", "stereo": "pida-stereo-v1"}


class WeightsError(RuntimeError):
    """A weight file is missing, corrupt or of the wrong kind."""


def save_weights(path: Path, kind: str, config: dict, model, meta: dict | None = None) -> None:
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    payload = {"format": FORMATS[kind], "config": config, "state_dict": state, "meta": meta or {}}
    torch.save(payload, path)


def load_weights(path: Path, kind: str) -> dict:
    """The checked payload of a weight file of ``kind`` (``detector`` or ``stereo``)."""
    import torch

    path = Path(path)
    hint = f"run `pida-train {kind}` to write it"
    if not path.is_file():
        raise WeightsError(f"{kind} weights not found at {path}; {hint}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise WeightsError(f"{kind} weights at {path} are unreadable ({exc}); {hint}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMATS[kind]:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise WeightsError(
            f"{path} is not a {kind} weight file (format {found!r}, expected "
            f"{FORMATS[kind]!r}); {hint}"
        )
    for key in ("config", "state_dict"):
        if key not in payload:
            raise WeightsError(f"{kind} weights at {path} lack {key!r}; {hint}")
    return payload


def load_into(model, payload: dict, path: Path, kind: str):
    """Load a checked payload into ``model``; a mismatch raises :class:`WeightsError`."""
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except (RuntimeError, KeyError) as exc:
        raise WeightsError(
            f"{kind} weights at {path} do not fit the model ({exc}); "
            f"run `pida-train {kind}` to write matching ones"
        ) from exc
    return model.eval()
