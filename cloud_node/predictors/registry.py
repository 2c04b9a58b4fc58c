"""The built-in predictor kinds: the scenario's ``kind`` -> the unit that implements it, and its class.

A unit is imported only when a scenario names its kind, and compiled only when its kernels are called.
"""

from __future__ import annotations

import importlib

# kind -> "module:Class" of its unit
KINDS = {
    "pid": "cloud_node.predictors.pid:PidPredictor",
    "high_gain": "cloud_node.predictors.high_gain:HighGainPredictor",
    "delayed_output": "cloud_node.predictors.delayed:DelayedOutput",
    "smith": "cloud_node.predictors.smith:SmithPredictor",
    "kalman": "cloud_node.predictors.kalman:KalmanPredictor",
}


def predictor_class(kind: str):
    """The predictor class of a built-in kind (its unit imported now)."""
    module, name = KINDS[kind].split(":")
    return getattr(importlib.import_module(module), name)
