"""Loading the shipped networks: :func:`load_detector` and :func:`load_stereo`.

Both read a weight file (by default the one shipped in ``autopilot/vision/weights/``),
check it (:mod:`autopilot.vision.weights`) and return the network in eval mode, or raise
:class:`autopilot.vision.weights.WeightsError` saying what is wrong and how to fix it.
"""

from __future__ import annotations

from pathlib import Path

from autopilot.vision.weights import (
    DETECTOR_FILE,
    STEREO_FILE,
    WeightsError,
    load_into,
    load_weights,
)


def load_detector(path: Path | str | None = None):
    """The face detector (:class:`autopilot.vision.detector.FaceDetector`)."""
    from autopilot.vision.detector import DetectorConfig, FaceDetector

    path = Path(path or DETECTOR_FILE)
    payload = load_weights(path, "detector")
    try:
        config = DetectorConfig.from_dict(payload["config"])
    except (TypeError, KeyError) as exc:
        raise WeightsError(f"detector weights at {path} have a bad config ({exc})") from exc
    return load_into(FaceDetector(config), payload, path, "detector")


def load_stereo(path: Path | str | None = None):
    """The stereo network (:class:`autopilot.vision.stereo_net.StereoNet`)."""
    from autopilot.vision.stereo_net import StereoConfig, StereoNet

    path = Path(path or STEREO_FILE)
    payload = load_weights(path, "stereo")
    try:
        config = StereoConfig.from_dict(payload["config"])
    except (TypeError, KeyError) as exc:
        raise WeightsError(f"stereo weights at {path} have a bad config ({exc})") from exc
    return load_into(StereoNet(config), payload, path, "stereo")
