"""Fusion of vision fixes of a (nearly) stationary target into one position estimate.

Local NED, metres. A constant-position Kalman filter per target: each fix from
perception (position and covariance) is weighed against the estimate; the estimate's
uncertainty grows by ``process_std`` m/sqrt(s) between fixes so a target that moves is
followed; fixes further than ``gate_sigma`` standard deviations away are rejected, and
after ``max_rejects`` rejections in a row the filter restarts on the new fix (the old
lock was wrong, or the target moved far).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Smallest 1-sigma (m) a fix is trusted to, whatever covariance perception reports.
MIN_FIX_SIGMA_M = 0.05


@dataclass
class TargetFilter:
    process_std: float = 0.1  # m/sqrt(s)
    gate_sigma: float = 4.0
    max_rejects: int = 5
    position: np.ndarray | None = None  # NED m, None before the first fix
    covariance: np.ndarray = field(default_factory=lambda: np.eye(3))
    time_s: float = 0.0
    rejects: int = 0

    def reset(self) -> None:
        self.position = None
        self.rejects = 0

    def update(
        self, time_s: float, fix: np.ndarray, fix_cov: np.ndarray | None, may_restart: bool = True
    ) -> bool:
        """Fuse one fix (NED m, 3x3 m^2 or None); True if it was accepted. A fix that
        may not restart the filter is only ever fused or rejected."""
        fix = np.asarray(fix, float)
        cov = np.eye(3) * MIN_FIX_SIGMA_M**2
        if fix_cov is not None and np.all(np.isfinite(fix_cov)):
            cov = np.asarray(fix_cov, float) + cov
        if self.position is None:
            self._start(time_s, fix, cov)
            return True
        p = self.covariance + np.eye(3) * self.process_std**2 * max(time_s - self.time_s, 0.0)
        s = p + cov
        innovation = fix - self.position
        if float(innovation @ np.linalg.solve(s, innovation)) > self.gate_sigma**2:
            self.rejects += may_restart
            if self.rejects > self.max_rejects:
                self._start(time_s, fix, cov)
                return True
            return False
        gain = p @ np.linalg.inv(s)
        self.position = self.position + gain @ innovation
        self.covariance = (np.eye(3) - gain) @ p
        self.time_s = time_s
        self.rejects = 0
        return True

    def _start(self, time_s: float, fix: np.ndarray, cov: np.ndarray) -> None:
        self.position = fix.copy()
        self.covariance = cov.copy()
        self.time_s = time_s
        self.rejects = 0
