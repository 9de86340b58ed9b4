"""Renders and training of the face detector and the stereo network (``pida-train``).

This package joins the simulated camera and worlds (:mod:`sim.camera`, :mod:`sim.world`)
and the vision models (:mod:`autopilot.vision`), so that the vision package itself needs
nothing of the world:

- :mod:`~autopilot.vision_training.data`: training and held-out frames rendered from
  seeded random worlds and the paper's room;
- :mod:`~autopilot.vision_training.train_detector`: training and evaluation of the detector;
- :mod:`~autopilot.vision_training.train_stereo`: training and evaluation of the stereo
  network, beside SGBM;
- :mod:`~autopilot.vision_training.train_cli`: ``pida-train detector|stereo [--eval]``.
"""
