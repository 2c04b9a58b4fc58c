"""The tracking controller of Section 4, fed by a predictor's q_hat, qd_hat."""

from __future__ import annotations

import numpy as np

from cloud_node.predictors import per_joint


class TrackingController:
    """u = Ku s, eq. (56), with s = eps' + alpha eps and eps = q_d - q_hat (52)-(53).

    With a model, the feedforward variant of Remark 4 adds Y_d theta =
    M(q_d) qdd_d + C(q_d, qd_d) qd_d (63).  Remark 4 prints u = -Y_d theta + Ku s;
    the sign here is +, because (54) carries +Y theta - u, so cancelling Y theta
    needs +Y_d theta in u (with -Y_d theta the term would double, not cancel).
    """

    def __init__(self, dof: int, Ku, alpha: float, feedforward_model=None):
        self.dof = dof
        self.Ku = per_joint(Ku, dof, "Ku")
        self.alpha = float(alpha)
        self.model = feedforward_model
        # Ku s = G [eps; eps'] with G = [alpha Ku, Ku], Ku diagonal: one product on the stacked error.
        self._gain = np.hstack([np.diag(self.alpha * self.Ku), np.diag(self.Ku)])
        self._error = np.zeros(2 * dof)

    def __call__(self, q_d, qd_d, qdd_d, q_hat, qd_hat) -> np.ndarray:
        s = (qd_d - qd_hat) + self.alpha * (q_d - q_hat)
        u = self.Ku * s
        if self.model is not None:
            u = u + self.model.inverse_dynamics(q_d, qd_d, qdd_d)
        return u

    def command(self, x_d: np.ndarray, qdd_d: np.ndarray, x_hat: np.ndarray) -> np.ndarray:
        """The same u (56) from stacked states x_d = [q_d; qd_d], x_hat = [q_hat; qd_hat]; a new array."""
        np.subtract(x_d, x_hat, out=self._error)
        u = self._gain.dot(self._error)
        if self.model is not None:
            n = self.dof
            u += self.model.inverse_dynamics(x_d[:n], x_d[n:], qdd_d)
        return u
