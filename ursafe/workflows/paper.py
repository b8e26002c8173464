"""The paper's published values, quoted beside ours in the reports (never used to compute).

Validation RMS (Figure 2 text), drive gains and motor/friction parameters (Table 2),
observer computation times and tuning judgement (Table 3), detection times of the
hard and the soft collision (Tables 4-5).
"""

from __future__ import annotations

#: Validation RMS of the torque prediction on the real UR10e [N m], per joint.
PAPER_RMS = [2.81, 4.16, 1.90, 0.70, 0.65, 0.46]
#: Identified drive gains K [N m / A] (Table 2; the authors' published ``drvGains``).
PAPER_GAINS = [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]
#: The robot those values are of (the paper's arm).
PAPER_ROBOT = "ur10e"
#: cond(W_b) the paper reports for its N = 12, T = 30 s trajectory (its base columns).
PAPER_COND = 93.27
#: Paper Table 3 (ms per step on a 2.3 GHz laptop) and its tuning judgement.
PAPER_TABLE3 = {
    "momentum": (0.028, "yes", "yes"),
    "ndob": (0.146, "yes", "yes"),
    "sliding": (0.032, "no", "yes"),
    "kalman": (0.294, "no", "yes"),
    "filtered": (0.028, "yes", "no"),
}
#: The same C++ library built on this machine class with -O2, ms per step.
CPP_O2 = {
    "momentum": 0.0029,
    "ndob": 0.0045,
    "sliding": 0.0033,
    "kalman": 0.0105,
    "filtered": 0.0032,
}
#: Paper Table 2 (motor and friction parameters) for comparison.
PAPER_TABLE2 = {
    "J": [0.0, 3.7434, 0.0, 0.0708, 0.2342, 0.4365],
    "fv": [21.256, 20.221, 10.378, 3.575, 2.491, 3.026],
    "fc": [12.548, 13.266, 4.994, 1.998, 2.690, 2.298],
    "f0": [0.196, -0.754, 0.198, 0.055, -0.0096, 0.0425],
}
#: Paper Table 4: detection time per joint (joints 1-4, s in its log's time base), hard.
PAPER_TABLE4: dict[str, list[float | None]] = {
    "beta=30": [21.642, 21.654, 21.664, 21.632],
    "beta=5": [21.642, 21.674, None, 21.632],
    "UR": [21.642, 21.654, 21.664, 21.632],
}
#: Paper Table 5: the same for the soft collision.
PAPER_TABLE5: dict[str, list[float | None]] = {
    "beta=30": [18.052, 18.082, 18.178, None],
    "beta=5": [18.02, 18.136, 18.198, None],
    "UR": [18.042, 18.072, 18.208, None],
}
