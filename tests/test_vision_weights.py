"""Weight files: the shipped ones load; missing, corrupt or mismatched ones fail clearly."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from autopilot.vision.detector import DetectorConfig, FaceDetector  # noqa: E402
from autopilot.vision.models import load_detector, load_stereo  # noqa: E402
from autopilot.vision.stereo_net import StereoNet  # noqa: E402
from autopilot.vision.weights import (  # noqa: E402
    DETECTOR_FILE,
    STEREO_FILE,
    WeightsError,
    save_weights,
)


def test_shipped_weights_load_and_are_small():
    detector, stereo = load_detector(), load_stereo()
    assert isinstance(detector, FaceDetector) and not detector.training
    assert isinstance(stereo, StereoNet) and not stereo.training
    for path in (DETECTOR_FILE, STEREO_FILE):
        assert path.stat().st_size < 2_000_000


def test_missing_file_names_the_command_that_writes_it(tmp_path):
    with pytest.raises(WeightsError, match=r"not found .*pida-train detector"):
        load_detector(tmp_path / "nothing.pt")
    with pytest.raises(WeightsError, match=r"not found .*pida-train stereo"):
        load_stereo(tmp_path / "nothing.pt")


def test_corrupt_file_is_reported_unreadable(tmp_path):
    bad = tmp_path / "detector.pt"
    bad.write_bytes(DETECTOR_FILE.read_bytes()[:1000])
    with pytest.raises(WeightsError, match="unreadable"):
        load_detector(bad)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a weight file at all")
    with pytest.raises(WeightsError, match="unreadable"):
        load_stereo(junk)


def test_wrong_kind_and_wrong_shapes_are_refused(tmp_path):
    with pytest.raises(WeightsError, match="not a detector weight file"):
        load_detector(STEREO_FILE)
    other = tmp_path / "other.pt"
    model = FaceDetector(DetectorConfig(fpn_channels=16))
    # A config that does not describe the saved tensors.
    save_weights(other, "detector", DetectorConfig().to_dict(), model)
    with pytest.raises(WeightsError, match="do not fit the model"):
        load_detector(other)
    torch.save({"format": "pida-detector-v1"}, tmp_path / "partial.pt")
    with pytest.raises(WeightsError, match="lack 'config'"):
        load_detector(tmp_path / "partial.pt")
