"""The Coulomb friction transition, identified per joint from the data (paper Eq. 3, §2.1).

The linear friction of Eq. (3), ``fv qd + fc sign(qd) + f0``, needs a model of the
Coulomb term near zero velocity. Instead of a configured constant, each joint's
transition is *selected from the identification data*, together with the other
parameters, by cross-validated prediction error:

* ``sign``  : ``c = sign(qd)`` (the paper's Eq. 3);
* ``tanh``  : ``c = tanh(qd / eps)``, ``eps`` on a log grid [rad/s];
* ``hold``  : the rate-independent presliding state of :mod:`ursafe.model.friction`
  (``c <- s + (c - s) exp(-|dx| / delta)``), ``delta`` on a log grid [rad];

optionally with a Stribeck term ``fs exp(-(qd / vs)^2) c`` (``vs`` on a grid, the best
refined, ``fs`` linear). For a given choice of every joint's transition the model is linear in all
parameters: the Coulomb column of joint ``i`` in W_b (Eq. 5) is ``c_i`` on joint i's
rows, and a Stribeck column is added. The search is coordinate descent over the
joints (two sweeps), each candidate scored by ``K``-fold cross-validation over time
blocks of the weighted least-squares fit (Frisch-Waugh-Lovell: the rigid-body part is
projected out once per fold, so a candidate costs one thin projection). The weights
are per run and joint, ``1 / sigma`` of a first fit's residual (each run with its own
noise level).

After the search every joint's choice is checked against the score's own uncertainty
(the one-standard-error rule, :func:`resolution`): the candidates whose held-out error
exceeds the best one's by at most one standard error of the paired per-block difference
are indistinguishable from it. When their widths span a wide range the data do not
resolve the joint's transition, and the arg-min (noise) is replaced by the median width
of the joints that are resolved (:func:`fallback_width`). A Stribeck term must gain more
than its standard error too. The decision is recorded per joint
(:attr:`TransitionChoice.resolved`, ``reason``, ``indistinguishable``, ``argmin``).

The result (:class:`TransitionChoice`) builds the observation matrix of any run
(:meth:`TransitionChoice.observation_matrix`) and the friction block the observers use
(:func:`friction_block`).
"""

from __future__ import annotations

from ursafe.estimation.transition.choice import (
    DELTA_GRID,
    EPS_GRID,
    KINDS,
    MIN_GAIN,
    RESOLVED_SPAN,
    SE_RULE,
    VS_FRACTIONS,
    VS_REFINE,
    Candidate,
    TransitionChoice,
    coulomb_columns,
    fixed_choice,
    friction_block,
    replace_coulomb,
    stack_rows,
    stribeck_columns,
)
from ursafe.estimation.transition.crossval import (
    paired_se,
)
from ursafe.estimation.transition.search import (
    Resolution,
    fallback_width,
    resolution,
    select_transition,
)

__all__ = [
    "KINDS",
    "EPS_GRID",
    "DELTA_GRID",
    "VS_FRACTIONS",
    "VS_REFINE",
    "MIN_GAIN",
    "SE_RULE",
    "RESOLVED_SPAN",
    "Candidate",
    "TransitionChoice",
    "coulomb_columns",
    "replace_coulomb",
    "stack_rows",
    "fixed_choice",
    "stribeck_columns",
    "friction_block",
    "paired_se",
    "Resolution",
    "resolution",
    "fallback_width",
    "select_transition",
]
