"""The paper's scenarios, reproduced as runnable flights with metrics and plots, and the
stability analysis of the closed loop about hover (:mod:`~autopilot.scenarios.stability`).

Scenarios join the simulated world and the controllers: they fly, or linearise, the real
airframe model.
"""
