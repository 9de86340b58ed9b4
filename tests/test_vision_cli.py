"""``pida-vision`` on user images of any size, and a tiny ``pida-train`` smoke run."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from autopilot.vision import cli  # noqa: E402
from autopilot.vision.metrics import box_iou_np  # noqa: E402
from autopilot.vision_training import train_cli  # noqa: E402
from common.rotation import quat_from_euler  # noqa: E402
from sim.camera import StereoCamera  # noqa: E402
from sim.world import named_world  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    world = named_world("paper-room")
    cam = StereoCamera(world, seed=2)
    pos = world.target_face_center + np.array([-2.5, -2.5, -0.8])
    rel = world.target_face_center - pos
    q = quat_from_euler(0.0, np.arctan2(-rel[2], np.hypot(*rel[:2])), np.arctan2(rel[1], rel[0]))
    frame = cam.render(pos, q)
    out = tmp_path_factory.mktemp("pair")
    # An odd size: the tools must accept any.
    crop = np.s_[3:230, 5:318]
    for name, img in (("left", frame.left), ("right", frame.right)):
        cv2.imwrite(str(out / f"{name}.png"), cv2.cvtColor(img[crop], cv2.COLOR_RGB2BGR))
    box = frame.target_box - np.array([5, 3, 5, 3])
    return out, box, frame.disparity[crop]


def test_detect_prints_json_boxes(pair, capsys):
    out, box, _ = pair
    assert cli.main(["detect", str(out / "left.png"), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert isinstance(found, list) and found
    assert set(found[0]) == {"box", "score"} and len(found[0]["box"]) == 4
    assert box_iou_np(np.array([found[0]["box"]]), box[None])[0, 0] > 0.5


@pytest.mark.parametrize("method", ["sgbm", "psmnet"])
def test_depth_writes_disparity_of_the_left_image(pair, tmp_path, method):
    out, _, truth = pair
    dest = tmp_path / "disp.npy"
    args = ["depth", str(out / "left.png"), str(out / "right.png"), "--out", str(dest)]
    assert cli.main([*args, "--method", method, "--max-disparity", "40"]) == 0
    disp = np.load(dest)
    assert disp.shape == truth.shape and disp.dtype == np.float32
    cols = np.arange(disp.shape[1])[None, :]
    # No disparity that would put the match outside the right image.
    assert not (np.isfinite(disp) & (cols < disp - 0.5)).any()
    assert np.isnan(disp[truth > 2][cols.repeat(len(truth), 0)[truth > 2] == 0]).all()
    known = np.isfinite(disp) & (truth > 0) & (truth < 40)
    assert known.mean() > 0.5
    assert np.median(np.abs(disp[known] - truth[known])) < 1.0


def test_cli_errors(tmp_path, capsys):
    assert cli.main(["detect", str(tmp_path / "missing.png")]) == 1
    assert "cannot read image" in capsys.readouterr().err
    assert cli.main(["detect", __file__, "--weights", str(tmp_path / "none.pt")]) == 1


def test_train_smoke_then_eval(tmp_path, capsys):
    weights = tmp_path / "det.pt"
    common = [
        "--weights",
        str(weights),
        "--n-eval",
        "4",
        "--n-paper-room",
        "3",
        "--threads",
        "1",
        "--no-progress",
        "--json",
    ]
    assert train_cli.main(["detector", "--n-train", "16", "--epochs", "1", *common]) == 0
    trained = json.loads(capsys.readouterr().out)
    assert {"ap50", "ap75", "ms_per_frame"} <= set(trained)
    assert weights.is_file()
    assert train_cli.main(["detector", "--eval", *common]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["n_frames"] == 4
    assert evaluated["ap50"] == pytest.approx(trained["ap50"], nan_ok=True)
    assert evaluated["paper_room"]["n_frames"] == 3
