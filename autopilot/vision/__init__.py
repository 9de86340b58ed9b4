"""Perception (Sec. VII): find the target's face and measure where it is.

Modules, each with one job:

- :mod:`~autopilot.vision.perception`: :class:`TargetPerception`, the pipeline the flight
  stack calls once per stereo frame: ``update(frame, position_ned, quaternion) ->
  TargetMeasurement`` (box, visible, camera/body/NED position with covariance);
- :mod:`~autopilot.vision.detector`: the RetinaNet-style detector with the two-step
  refinement (Eq 38-42); :mod:`~autopilot.vision.losses`: focal and IoU losses;
- :mod:`~autopilot.vision.tracker`: the ant-colony tracker (multi-region histograms,
  continuous ant colony filter);
- :mod:`~autopilot.vision.stereo_net`: the PSMNet-style stereo network;
  :mod:`~autopilot.vision.sgbm`: OpenCV's SGBM;
- :mod:`~autopilot.vision.localisation`: Eq 43-46 with uncertainty;
- :mod:`~autopilot.vision.models` and :mod:`~autopilot.vision.weights`: loading and
  checking the shipped weight files;
- :mod:`~autopilot.vision.metrics`: detection and disparity metrics;
  :mod:`~autopilot.vision.cli`: ``pida-vision``.

The package knows nothing of the simulated world: rendering training data and training
the networks on it (``pida-train``) is :mod:`autopilot.vision_training`.

Importing this package does not import torch: only the network modules do, so the
flight stack (vehicle, control, airframe) stays free of it.
"""

from autopilot.vision.perception import PerceptionConfig, TargetMeasurement, TargetPerception

__all__ = ["PerceptionConfig", "TargetMeasurement", "TargetPerception"]
