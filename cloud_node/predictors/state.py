"""What every predictor unit's state has, and the stacking of several predictors of one kind into one state.

A kind of built-in predictor is a unit (a module of this package): a ``State`` (a NamedTuple of arrays, row p
for predictor p), ``new_state`` and its row kernels (``reset_row``, ``advance_row``, ``correct_row``; see
cloud_node.predictors.tick).  A cloud stacks its predictors of one kind into one state of that kind, so a
tick calls each kind's kernels once for all its rows; a predictor made on its own has a state of one row.
A unit's state holds only its own kind's fields: a scenario compiles the kernels of the kinds it uses.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

# The fields of every unit's state, first in its NamedTuple, as ``common`` makes them:
#   index (P,) int64: the row's predictor among the cloud's built-in ones (CloudNode.builtin)
#   model_based (P,) int64: 1 when f of eq. (5) comes from the cloud's model, 0 for f = 0
#   x (P, 2n): the prediction [q_hat; qd_hat] at time t [rad, rad/s]
#   t (P,): time of x [s]
#   s_last (P,): sample time of the last measurement used [s]; NaN: none yet
#   stale (P,) int64: measurements that could not be used (older than the last, or than the kept past)
#   integration_dt (P,): longest integration sub-step [s]
COMMON = ("index", "model_based", "x", "t", "s_last", "stale", "integration_dt")


def unit_state(module: str, *own: str):
    """A unit's ``State``: a NamedTuple of arrays, the COMMON fields first, then the unit's ``own`` (in order),
    defined as the module ``module``'s own class (the class of a state names the unit that runs it)."""
    cls = NamedTuple("State", [(name, np.ndarray) for name in (*COMMON, *own)])
    cls.__module__ = module
    return cls


def zeros(*shape, dtype=float) -> np.ndarray:
    return np.zeros(shape, dtype=dtype)


def common(rows: int, dof: int) -> dict:
    """The common fields of a state of ``rows`` predictors of ``dof`` joints, by name."""
    P, n = int(rows), int(dof)
    return dict(index=np.arange(P, dtype=np.int64), model_based=zeros(P, dtype=np.int64), x=zeros(P, 2 * n),
                t=zeros(P), s_last=np.full(P, np.nan), stale=zeros(P, dtype=np.int64),
                integration_dt=np.full(P, 1e-3))


def stack(states: list) -> object:
    """One state holding the rows of ``states`` (all of one kind) in order; a field sized by a capacity (its
    second axis onwards) is padded with zeros to the largest."""
    cls = type(states[0])
    fields = []
    for name in cls._fields:
        parts = [getattr(s, name) for s in states]
        shape = tuple(max(p.shape[k] for p in parts) for k in range(1, parts[0].ndim))
        out = np.zeros((sum(len(p) for p in parts), *shape), dtype=parts[0].dtype)
        row = 0
        for p in parts:
            out[(slice(row, row + len(p)), *(slice(0, k) for k in p.shape[1:]))] = p
            row += len(p)
        fields.append(out)
    return cls(*fields)


def history_capacity(horizon_s: float, tick_s: float) -> int:
    """Entries a history needs to cover ``horizon_s`` at one entry per ``tick_s``, twice over, so that it is
    compacted (entries older than the horizon dropped) once per horizon at most."""
    return 2 * int(math.ceil(horizon_s / tick_s)) + 16
