"""The checks of the drive-gain problem: the methods, the fixed gains and the warnings
of a poorly determined gain (see :mod:`ursafe.estimation.drive_gains`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ursafe.errors import InputError

#: how progress lines name the methods
METHOD_LABELS = {"oe": "output-error", "sdp": "SDP", "ols": "OLS", "tls": "TLS"}

#: a gain is reported as poorly determined below this payload signal ratio ...
MIN_SIGNAL_RATIO = 3.0
#: ... with a robust relative standard deviation above this, or when ...
MAX_REL_STD = 0.05
#: ... the OLS and SDP gains differ by more than this fraction
MAX_METHOD_SPREAD = 0.25


def parse_fixed_gains(
    spec: Mapping[Any, Any] | Sequence[Any], where: str, n: int | None = None
) -> dict[int, float]:
    """Fixed gains from ``["1=10.0", ...]`` (CLI) or ``{"1": 10.0}`` (TOML), 1-based joints.

    Returns ``{0-based joint: gain}``; a malformed entry (or, given the number of
    joints ``n``, a joint that does not exist or a non-positive gain) is an error
    naming ``where``.
    """
    items = list(spec.items()) if isinstance(spec, dict) else []
    if not isinstance(spec, dict):
        for s in spec:
            if "=" not in str(s):
                raise InputError(f"{where}: expected J=VALUE (e.g. 1=10.0), got {s!r}")
            joint, value = str(s).split("=", 1)
            items.append((joint, value))
    out: dict[int, float] = {}
    for j, v in items:
        try:
            if isinstance(v, bool):
                raise TypeError
            jj, vv = int(str(j).strip()), float(v)
        except (TypeError, ValueError):
            raise InputError(f"{where}: expected joint=gain numbers, got {j!r}={v!r}") from None
        if jj < 1:
            raise InputError(f"{where}: joints are numbered from 1, got {jj}")
        if jj - 1 in out:
            raise InputError(f"{where}: joint {jj} given twice")
        out[jj - 1] = vv
    if n is not None:
        try:
            _check_fixed(out, n)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    return out


def _check_fixed(fixed: dict[int, float] | None, n: int, min_gain: float = 0.0) -> dict[int, float]:
    out: dict[int, float] = {}
    for j, v in (fixed or {}).items():
        if not (isinstance(j, int | np.integer) and 0 <= j < n):
            raise InputError(
                f"fixed drive gain: joint {j + 1 if isinstance(j, int) else j!r} does not"
                f" exist (the robot has {n} joints)"
            )
        if not (np.isfinite(v) and v > max(min_gain, 0.0)):
            raise InputError(f"fixed drive gain of joint {j + 1}: {v!r} is not a positive number")
        out[int(j)] = float(v)
    if len(out) == n:
        raise InputError("every drive gain is fixed: there is nothing to identify")
    return out


def _warnings(
    methods: dict[str, np.ndarray],
    ratio: np.ndarray,
    std: np.ndarray,
    fixed: dict[int, float],
    method: str = "sdp",
) -> list[str]:
    """One message per poorly determined gain (TLS, unconstrained, is shown, not judged).

    Poorly determined: OLS and SDP differ by more than MAX_METHOD_SPREAD (with the
    output error the returned gain and the SDP's too), or the payload signal ratio is
    below MIN_SIGNAL_RATIO and the robust relative standard deviation (of the returned
    ``method``'s gain) above MAX_REL_STD (a joint the known mass does not act on can
    still be pinned by the joints it shares parameters with; then its std is small).
    """
    out = []
    for j in range(ratio.shape[0]):
        if j in fixed:
            continue
        k_ols, k_tls, k_sdp = (float(methods[m][j]) for m in ("ols", "tls", "sdp"))
        k = float(methods[method][j])
        spread = abs(k_ols - k_sdp) / max(abs(k_sdp), 1e-12)
        rel_std = float(std[j]) / max(abs(k), 1e-12)
        why = []
        if ratio[j] < MIN_SIGNAL_RATIO and rel_std > MAX_REL_STD:
            why.append(
                f"the payload's known mass changes its torque by only {ratio[j]:.2g}x what"
                " the model leaves unexplained (least squares then pulls the gain towards 0)"
                if ratio[j] > 1e-6
                else "the payload's known mass does not act on this joint (only its unknown"
                " inertia does)"
            )
            why.append(f"relative standard deviation {100 * rel_std:.0f} %")
        if spread > MAX_METHOD_SPREAD:
            why.append(f"OLS and SDP differ by {100 * spread:.0f} %")
        if method == "oe" and abs(k - k_sdp) / max(abs(k_sdp), 1e-12) > MAX_METHOD_SPREAD:
            why.append(f"the output error and the SDP differ by {100 * abs(k / k_sdp - 1):.0f} %")
        if why:
            listed = f"OLS / TLS / SDP: {k_ols:.3g} / {k_tls:.3g} / {k_sdp:.3g}"
            if method == "oe":
                listed = f"OLS / TLS / SDP / OE: {k_ols:.3g} / {k_tls:.3g} / {k_sdp:.3g} / {k:.3g}"
            out.append(
                f"drive gain of joint {j + 1} is poorly determined by this experiment: "
                + "; ".join(why)
                + f" ({listed}). Use a"
                " heavier or more offset payload or a trajectory that moves this joint"
                f" more, or fix the gain if it is known (--fix-gain {j + 1}=VALUE)"
            )
    return out
