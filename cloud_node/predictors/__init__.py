"""State predictors for an n-DOF arm whose positions reach the cloud late (eq. 2).

Each built-in kind is a unit, a module of this package with its own state and kernels: the paper's PID
predictor (11)-(17) (:mod:`.pid`), the high-gain predictor (85) (:mod:`.high_gain`), the delayed output
(:mod:`.delayed`), the age-aware Smith predictor (:mod:`.smith`) and the Kalman filter with out-of-sequence
measurements (:mod:`.kalman`).  :mod:`.registry` names them; :mod:`.tick` runs a cloud's units.
"""

from cloud_node.predictors.builtin import BuiltinPredictor, per_joint
from cloud_node.predictors.state import history_capacity, stack

__all__ = ["BuiltinPredictor", "history_capacity", "per_joint", "stack"]
