"""Training and evaluation of the face detector on rendered data.

Seeded end to end: the training set, the crops, the initial weights and the batch order
all come from ``seed``; the held-out set from ``seed + 1000`` (other worlds, other
poses), plus views of ``paper-room`` from 2-9 m (a world never trained on). Training
runs on 160x128 crops of 320x240 renders (the network is fully
convolutional); evaluation runs on whole held-out frames.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from autopilot.vision.detector import (
    DetectorConfig,
    FaceDetector,
    detector_loss,
    predict,
    to_tensor,
)
from autopilot.vision.metrics import average_precision
from autopilot.vision.weights import DETECTOR_FILE, save_weights
from autopilot.vision_training.data import RenderedSet, paper_room_set, render_set

CROP = (160, 128)  # width, height


@dataclass(frozen=True)
class DetectorTraining:
    n_train: int = 1600
    n_eval: int = 300
    n_paper_room: int = 80
    epochs: int = 10
    batch: int = 16
    lr: float = 3e-3
    seed: int = 1
    two_step: bool = True
    threads: int = 2


def _crop_batch(data: RenderedSet, idx: np.ndarray, rng: np.random.Generator):
    cw, ch = CROP
    height, width = data.left.shape[1:3]
    images = np.empty((len(idx), ch, cw, 3), np.uint8)
    boxes = np.zeros((len(idx), 4), np.float32)
    valid = np.zeros(len(idx), bool)
    for j, i in enumerate(idx):
        box = data.boxes[i]
        if data.valid[i] and rng.random() < 0.75 and box[2] - box[0] < cw and box[3] - box[1] < ch:
            x_lo, x_hi = max(0, int(np.ceil(box[2])) - cw), min(int(box[0]), width - cw)
            y_lo, y_hi = max(0, int(np.ceil(box[3])) - ch), min(int(box[1]), height - ch)
            x0 = int(rng.integers(x_lo, max(x_hi, x_lo) + 1))
            y0 = int(rng.integers(y_lo, max(y_hi, y_lo) + 1))
        else:
            x0, y0 = int(rng.integers(0, width - cw + 1)), int(rng.integers(0, height - ch + 1))
        crop = data.left[i, y0 : y0 + ch, x0 : x0 + cw]
        b = box - np.array([x0, y0, x0, y0], np.float32)
        clipped = np.clip(b, 0, [cw, ch, cw, ch])
        inside = (clipped[2] - clipped[0]) * (clipped[3] - clipped[1])
        area = (b[2] - b[0]) * (b[3] - b[1])
        ok = bool(data.valid[i]) and area > 0 and inside / area > 0.6
        if rng.random() < 0.5:
            crop = crop[:, ::-1]
            clipped = np.array([cw - clipped[2], clipped[1], cw - clipped[0], clipped[3]])
        gain = rng.uniform(0.75, 1.25)
        images[j] = np.clip(crop.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        boxes[j] = clipped if ok else 0.0
        valid[j] = ok
    return to_tensor(images), torch.from_numpy(boxes), torch.from_numpy(valid)


def evaluate_detector(
    model: FaceDetector, data: RenderedSet, score_threshold: float = 0.05
) -> dict[str, float]:
    """AP@0.5 and AP@0.75 on whole frames, and the mean time per frame (ms)."""
    model.eval()
    detections = []
    t0 = time.perf_counter()
    for i in range(len(data.left)):
        boxes, scores = predict(model, to_tensor(data.left[i]), score_threshold)[0]
        detections.append((boxes.numpy(), scores.numpy()))
    ms = (time.perf_counter() - t0) * 1e3 / len(data.left)
    return {
        "ap50": average_precision(detections, data.boxes, data.valid, 0.5),
        "ap75": average_precision(detections, data.boxes, data.valid, 0.75),
        "ms_per_frame": ms,
        "n_frames": len(data.left),
        "n_targets": int(data.valid.sum()),
    }


def train_detector(
    cfg: DetectorTraining, out: Path = DETECTOR_FILE, progress: bool = True
) -> tuple[FaceDetector, dict]:
    """Render, train, evaluate on held-out renders and write the weights to ``out``."""
    from tqdm import tqdm

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    with tqdm(total=cfg.n_train, desc="render train", disable=not progress) as bar:
        train = render_set(cfg.n_train, cfg.seed, progress=bar)
    model = FaceDetector(DetectorConfig(two_step=cfg.two_step))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    steps_per_epoch = cfg.n_train // cfg.batch
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, cfg.lr, total_steps=cfg.epochs * steps_per_epoch, pct_start=0.15
    )
    t0 = time.perf_counter()
    for epoch in range(cfg.epochs):
        model.train()
        order = rng.permutation(cfg.n_train)
        bar = tqdm(
            range(steps_per_epoch),
            desc=f"detector epoch {epoch + 1}/{cfg.epochs}",
            disable=not progress,
        )
        for s in bar:
            idx = order[s * cfg.batch : (s + 1) * cfg.batch]
            x, gt, valid = _crop_batch(train, idx, rng)
            losses = detector_loss(model, model(x), gt, valid, (x.shape[2], x.shape[3]))
            loss = sum(losses.values())
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            sched.step()
            bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in losses.items()})
    train_s = time.perf_counter() - t0
    with tqdm(total=cfg.n_eval, desc="render held-out", disable=not progress) as bar:
        held_out = render_set(cfg.n_eval, cfg.seed + 1000, progress=bar)
    metrics = evaluate_detector(model, held_out)
    paper = evaluate_detector(model, paper_room_set(cfg.n_paper_room, cfg.seed + 3000))
    metrics |= {"paper_room": paper, "train_s": train_s}
    meta = {"training": cfg.__dict__, "metrics": metrics}
    save_weights(out, "detector", model.config.to_dict(), model, meta)
    return model, metrics
