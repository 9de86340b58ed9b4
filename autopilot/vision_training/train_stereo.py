"""Training and evaluation of the stereo network on rendered pairs, beside SGBM.

Seeded: training pairs from ``seed``, held-out pairs from ``seed + 1000``. Training runs
on random crops (``crop`` width x height) with a smooth-L1 loss on pixels whose true
disparity is in range; evaluation on whole held-out frames gives, for the network and
for OpenCV's SGBM on the same pairs, the end-point error, bad-2 % and coverage, and the
target depth error at 2, 5 and 10 m (the face localised from each method's disparity
inside the true face box with :func:`autopilot.vision.localisation.localise_box`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the usual torch alias

from autopilot.vision.localisation import StereoGeometry, localise_box
from autopilot.vision.metrics import disparity_errors
from autopilot.vision.sgbm import sgbm_disparity
from autopilot.vision.stereo_net import StereoConfig, StereoNet, predict_disparity
from autopilot.vision.weights import STEREO_FILE, save_weights
from autopilot.vision_training.data import RenderedSet, render_set, sample_pose
from sim.camera import StereoCamera, StereoRig
from sim.world import random_world

DEPTHS_M = (2.0, 5.0, 10.0)
# Training views: closer and more often looking past the target than the detector's.
NEAR = {"distance_range": (0.8, 7.0), "look_away": 0.35}


@dataclass(frozen=True)
class StereoTraining:
    n_train: int = 480
    n_eval: int = 40
    n_depth: int = 12
    steps: int = 3000
    batch: int = 4
    crop: tuple[int, int] = (160, 64)
    lr: float = 1e-3
    seed: int = 2
    threads: int = 2


def _batch(data: RenderedSet, rng: np.random.Generator, cfg: StereoTraining):
    cw, ch = cfg.crop
    n, height, width = data.left.shape[:3]
    idx = rng.integers(0, n, cfg.batch)
    x0 = rng.integers(0, width - cw + 1, cfg.batch)
    y0 = rng.integers(0, height - ch + 1, cfg.batch)
    sl = [np.s_[i, y : y + ch, x : x + cw] for i, x, y in zip(idx, x0, y0, strict=True)]

    def stack(arr):
        return torch.from_numpy(np.stack([arr[s] for s in sl]))

    left = stack(data.left).permute(0, 3, 1, 2).float() / 255
    right = stack(data.right).permute(0, 3, 1, 2).float() / 255
    gain = torch.from_numpy(rng.uniform(0.8, 1.2, (cfg.batch, 1, 1, 1))).float()
    return (left * gain).clamp(0, 1), (right * gain).clamp(0, 1), stack(data.disparity)


def _in_range(disp: np.ndarray, max_disparity: int) -> np.ndarray:
    return (disp > 0) & (disp < max_disparity)


def evaluate_stereo(model: StereoNet, data: RenderedSet) -> dict[str, dict[str, float]]:
    """EPE, bad-2 %, coverage and ms per frame of the network and of SGBM."""
    dmax = model.config.max_disparity
    results = {}
    for name in ("psmnet", "sgbm"):
        errs, t_total = [], 0.0
        for i in range(len(data.left)):
            t0 = time.perf_counter()
            if name == "psmnet":
                pred = predict_disparity(model, data.left[i], data.right[i])
            else:
                pred = sgbm_disparity(data.left[i], data.right[i], dmax)
            t_total += time.perf_counter() - t0
            truth = data.disparity[i]
            valid = _in_range(truth, dmax)
            # Columns left of the disparity see nothing in the right image: no method can.
            valid &= np.arange(truth.shape[1])[None, :] >= truth
            errs.append(disparity_errors(pred, truth, valid))
        # A frame without a single known pixel has no EPE; its bad-2 % counts it.
        results[name] = {k: float(np.nanmean([e[k] for e in errs])) for k in errs[0]}
        results[name]["ms_per_frame"] = 1e3 * t_total / len(data.left)
    return results


def target_depth_errors(
    model: StereoNet, seed: int, n_per_depth: int, rig: StereoRig | None = None
) -> dict[str, dict[str, float]]:
    """Per method and target depth, the median and worst absolute depth error (m)."""
    rig = rig or StereoRig()
    geometry = StereoGeometry.from_rig(rig)
    rng = np.random.default_rng(seed)
    errors: dict[str, dict[float, list[float]]] = {
        m: {d: [] for d in DEPTHS_M} for m in ("psmnet", "sgbm", "truth")
    }
    for depth in DEPTHS_M:
        done = 0
        while done < n_per_depth:
            world = random_world(rng)
            camera = StereoCamera(world, rig, seed=int(rng.integers(1 << 31)))
            pos, q = sample_pose(world, rng, distance=depth, look_away=0.0)
            frame = camera.render(pos, q)
            if frame.target_box is None or frame.target_visible < 0.6:
                continue
            done += 1
            z_true = float(frame.target_cam[2])
            maps = {
                "psmnet": predict_disparity(model, frame.left, frame.right),
                "sgbm": sgbm_disparity(frame.left, frame.right, model.config.max_disparity),
                "truth": frame.disparity,
            }
            for method, disp in maps.items():
                point = localise_box(frame.target_box, disp, geometry)
                err = abs(point.position[2] - z_true) if point is not None else np.inf
                errors[method][depth].append(float(err))
    return {
        m: {f"{d:g}m_median": float(np.median(v[d])) for d in DEPTHS_M}
        | {f"{d:g}m_max": float(np.max(v[d])) for d in DEPTHS_M}
        for m, v in errors.items()
    }


def train_stereo(
    cfg: StereoTraining, out: Path = STEREO_FILE, progress: bool = True
) -> tuple[StereoNet, dict]:
    """Render, train, evaluate on held-out renders and write the weights to ``out``."""
    from tqdm import tqdm

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    with tqdm(total=cfg.n_train, desc="render train pairs", disable=not progress) as bar:
        train = render_set(cfg.n_train, cfg.seed, stereo=True, progress=bar, **NEAR)
    model = StereoNet(StereoConfig())
    dmax = model.config.max_disparity
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=cfg.steps, pct_start=0.1)
    t0 = time.perf_counter()
    model.train()
    bar = tqdm(range(cfg.steps), desc="stereo", disable=not progress)
    for _ in bar:
        left, right, truth = _batch(train, rng, cfg)
        pred = model(left, right)
        # Pixels whose match lies left of the crop cannot be matched: not in the loss.
        cols = torch.arange(truth.shape[2])[None, None, :]
        mask = (truth > 0) & (truth < dmax) & (cols >= truth)
        loss = F.smooth_l1_loss(pred[mask], truth[mask]) if mask.any() else pred.sum() * 0
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
    train_s = time.perf_counter() - t0
    with tqdm(total=cfg.n_eval, desc="render held-out pairs", disable=not progress) as bar:
        held_out = render_set(cfg.n_eval, cfg.seed + 1000, stereo=True, progress=bar)
    metrics = {
        "disparity": evaluate_stereo(model, held_out),
        "target_depth_error_m": target_depth_errors(model, cfg.seed + 2000, cfg.n_depth),
        "train_s": train_s,
    }
    save_weights(
        out, "stereo", model.config.to_dict(), model, {"training": cfg.__dict__, "metrics": metrics}
    )
    return model, metrics
