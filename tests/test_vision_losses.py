"""Focal loss (Eq 38-39), IoU loss (Eq 40) and the detector's two-step losses (Eq 41-42)."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from autopilot.vision.detector import (  # noqa: E402
    DetectorConfig,
    FaceDetector,
    decode,
    detector_loss,
)
from autopilot.vision.losses import focal_loss, iou_loss, paired_iou  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    # The test machine's two cores are shared: more threads only contend.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_focal_loss_matches_eq_38_by_hand():
    logits = torch.tensor([0.0, 0.0, 2.0, -1.0])
    targets = torch.tensor([1.0, 0.0, 1.0, 0.0])
    got = focal_loss(logits, targets, nu=0.25, tau=2.0)
    p = [0.5, 0.5, 1 / (1 + math.exp(-2.0)), 1 / (1 + math.exp(1.0))]
    # p_t = p for y = 1, 1 - p otherwise; nu_t = nu for y = 1, 1 - nu otherwise.
    expected = [
        -0.25 * (1 - p[0]) ** 2 * math.log(p[0]),
        -0.75 * p[1] ** 2 * math.log(1 - p[1]),
        -0.25 * (1 - p[2]) ** 2 * math.log(p[2]),
        -0.75 * p[3] ** 2 * math.log(1 - p[3]),
    ]
    assert got.tolist() == pytest.approx(expected, rel=1e-5)
    assert expected[0] == pytest.approx(0.043321, rel=1e-4)
    # tau = 0 and nu = 0.5 give half the cross-entropy.
    ce = torch.nn.functional.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    assert focal_loss(logits, targets, 0.5, 0.0).tolist() == pytest.approx((0.5 * ce).tolist())


def test_iou_loss_matches_eq_40_by_hand():
    pred = torch.tensor([[0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 4.0, 2.0], [5.0, 5.0, 6.0, 6.0]])
    gt = torch.tensor([[1.0, 1.0, 3.0, 3.0], [0.0, 0.0, 4.0, 2.0], [0.0, 0.0, 1.0, 1.0]])
    assert paired_iou(pred, gt).tolist() == pytest.approx([1 / 7, 1.0, 0.0])
    loss = iou_loss(pred, gt)
    assert loss[0].item() == pytest.approx(math.log(7.0), rel=1e-6)
    assert loss[1].item() == pytest.approx(0.0, abs=1e-6)
    assert math.isfinite(loss[2].item()) and loss[2].item() > 10


def test_decode_of_zero_deltas_is_the_anchor():
    anchors = torch.tensor([[10.0, 20.0, 18.0, 30.4]])
    assert decode(anchors, torch.zeros(1, 4))[0].tolist() == pytest.approx(anchors[0].tolist())


@pytest.mark.parametrize("two_step", [False, True])
def test_detector_losses_are_finite_and_fall_with_training(two_step):
    torch.manual_seed(0)
    model = FaceDetector(DetectorConfig(two_step=two_step))
    x = torch.rand(2, 3, 64, 96)
    gt = torch.tensor([[40.0, 20.0, 52.0, 36.0], [0.0, 0.0, 0.0, 0.0]])
    valid = torch.tensor([True, False])
    opt = torch.optim.Adam(model.parameters(), 3e-3)
    totals = []
    for _ in range(6):
        losses = detector_loss(model, model(x), gt, valid, (64, 96))
        assert set(losses) == ({"cls1", "reg1", "cls2", "reg2"} if two_step else {"cls1", "reg1"})
        total = sum(losses.values())
        assert torch.isfinite(total)
        opt.zero_grad()
        total.backward()
        opt.step()
        totals.append(float(total.detach()))
    assert totals[-1] < totals[0]
