"""Thresholds for a stated false-alarm rate: extreme-value fit of block maxima.

The paper's rule (§3.4) puts each bound 5-10 % beyond the collision-free extreme.
It says nothing about how often the bound is crossed without a collision. Here the
collision-free estimates are cut into *blocks* (whole runs of the task, or one long
run cut into pieces of ``block`` seconds), and for every joint ``i`` and side (upper:
:math:`\\hat\\tau_{d,i}`, lower: :math:`-\\hat\\tau_{d,i}`) -- a *channel* -- the
block maxima of the debounced estimate are fitted by a generalised extreme-value
(GEV) distribution (Fisher-Tippett; the maximum of many weakly dependent samples):

.. math::
    F(x) = \\exp\\left\\{-\\left[1 - k\\,\\frac{x - \\xi}{\\alpha}\\right]^{1/k}\\right\\}

(Hosking's parametrisation; :math:`k = 0` is the Gumbel law, :math:`k > 0` has an
upper end point). By default the shape is fixed at :math:`k = 0`: the residual is
light-tailed (filtered Gaussian sensor noise on a smooth model error), whose maxima
are in the Gumbel domain of attraction, and a shape estimated from tens of blocks
is too uncertain to extrapolate with (a fitted :math:`k > 0` puts an end point just
above the largest maximum seen, and the bounds are then crossed far more often than
stated). ``shape = "gev"`` fits :math:`k` as well. The parameters come from the
sample L-moments (Hosking, Wallis and Wood 1985), which are robust for the small
samples one has here and need no iterative solve. *Debounced*: with a debounce of
``m`` samples an event needs ``m`` consecutive samples beyond the bound, so the
series whose maxima matter is the running minimum over ``m`` samples.

An alarm is a block in which some channel exceeds its bound. For a requested rate
:math:`R` [1/h] and blocks of :math:`T_b` seconds the probability of an alarm per
block is :math:`p = R T_b / 3600`, shared equally among the :math:`2n` channels
(:math:`p_c = p / 2n`, the union bound: conservative when channels are dependent),
and each bound is the GEV quantile :math:`F^{-1}(1 - p_c)`. The expected rate at a
set of bounds is :math:`\\frac{3600}{T_b}\\sum_c (1 - F_c(u_c))`; its uncertainty
is a bootstrap over blocks (the same resampled blocks for every channel).

Assumptions, and where they fail:

* The block maxima are independent and identically distributed. That holds for
  repeated runs of one task (blocks = whole task periods); blocks shorter than the
  task period cover different motions and form a mixture, whose pooled tail is what
  is fitted (the expected number of exceeding blocks is still right on average,
  the extrapolation is weaker).
* The collision-free runs represent the future ones: same task, payload, model and
  temperature. Any change (another task, a heavier tool, a warm gearbox) moves the
  residual and voids the statement.
* Rates much below one per ``n_blocks`` blocks are an extrapolation of the fitted
  tail; the bootstrap interval says how far it can be trusted, and it is wide.
* At most one alarm per block is counted: at low rates alarms are rare and
  separate; at high rates (several per block) the statement undercounts.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = [
    "FalseAlarmFit",
    "block_maxima",
    "calibrate_bounds",
    "combined_statistic",
    "gev_fit",
    "gev_quantile",
    "gev_sf",
    "parse_rate",
]

MIN_BLOCKS = 10
_UNITS = {"s": 1 / 3600, "sec": 1 / 3600, "min": 1 / 60, "h": 1.0, "d": 24.0}


def parse_rate(text: str | float) -> float:
    """A false-alarm rate in alarms per hour from ``"1/10h"``, ``"1/10min"``,
    ``"0.5/h"``, ``"3/d"``, ``"1/600s"`` or a bare number (per hour).

    Raises
    ------
    InputError
        Unparsable, non-finite or non-positive rate.
    """
    if isinstance(text, int | float):
        rate = float(text)
    else:
        m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*/\s*([0-9.eE+-]*)\s*(s|sec|min|h|d)\s*", str(text))
        try:
            if m:
                count = float(m.group(1))
                span = float(m.group(2)) if m.group(2) else 1.0
                rate = count / (span * _UNITS[m.group(3)])
            else:
                rate = float(text)
        except (ValueError, ZeroDivisionError):
            rate = float("nan")
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(
            f"false-alarm rate {text!r}: expected e.g. 1/10h, 1/10min, 0.5/h (alarms per time)"
        )
    return rate


def _debounced(x: np.ndarray, m: int) -> np.ndarray:
    """Running minimum over ``m`` consecutive samples (N - m + 1, n)."""
    if m <= 1:
        return x
    if x.shape[0] < m:
        return x[:0]
    w = np.lib.stride_tricks.sliding_window_view(x, m, axis=0)
    return w.min(axis=-1)


def block_maxima(
    series: Sequence[np.ndarray],
    times: Sequence[np.ndarray],
    block: float | None = None,
    warmup: float = 0.0,
    min_samples: int = 1,
) -> tuple[np.ndarray, float]:
    """Block maxima of every channel.

    Parameters
    ----------
    series : (N, n) collision-free estimates, one array per run.
    times : (N,) time stamps of each run.
    block : block length [s]; None = each run (after the warm-up) is one block.
    warmup : seconds skipped at the start of each run.
    min_samples : debounce of the detector (consecutive samples out of band).

    Returns
    -------
    maxima : ndarray (n_blocks, 2 n)
        Columns ``0..n-1``: maxima of the debounced estimate (upper bounds);
        ``n..2n-1``: maxima of the debounced negated estimate (lower bounds).
    block_s : float
        Mean block length [s].
    """
    rows, lengths = [], []
    if block is not None and not (math.isfinite(block) and block > 0):
        raise InputError(f"false-alarm fit: block must be > 0 s, got {block}")
    for i, (s, t) in enumerate(zip(series, times, strict=True)):
        s = np.asarray(s, dtype=float)
        t = np.asarray(t, dtype=float)
        if s.ndim != 2 or t.shape != (s.shape[0],):
            raise InputError(f"false-alarm fit: series {i} has shape {s.shape}, times {t.shape}")
        if not np.all(np.isfinite(s)):
            raise InputError(f"false-alarm fit: series {i} has non-finite values")
        keep = t >= t[0] + warmup
        s, t = s[keep], t[keep]
        if t.size < 2:
            continue
        if block is None:
            edges = [(t[0], t[-1] + 1e-12)]
        else:
            nb = int(math.floor((t[-1] - t[0]) / block + 1e-9))
            edges = [(t[0] + k * block, t[0] + (k + 1) * block) for k in range(nb)]
        both = np.concatenate([s, -s], axis=1)
        for a, b in edges:
            sel = (t >= a) & (t < b)
            d = _debounced(both[sel], min_samples)
            if d.shape[0] == 0:
                continue
            rows.append(d.max(axis=0))
            lengths.append(b - a if block is not None else t[-1] - t[0])
    return (np.asarray(rows) if rows else np.zeros((0, 0))), (
        float(np.mean(lengths)) if lengths else 0.0
    )


def gev_fit(x: np.ndarray, shape: str = "gev") -> np.ndarray:
    """GEV parameters ``(xi, alpha, k)`` from sample L-moments, per column.

    Parameters
    ----------
    x : ndarray (..., m)
        Samples along the last axis (m >= 3); leading axes are fitted independently.
    shape : ``"gev"`` (fit k) or ``"gumbel"`` (k = 0: :math:`\\alpha = \\lambda_2/\\ln 2`,
        :math:`\\xi = \\lambda_1 - 0.5772\\,\\alpha`).

    Returns
    -------
    ndarray (..., 3)
        Location :math:`\\xi`, scale :math:`\\alpha > 0`, shape :math:`k` (Hosking's
        sign: :math:`k > 0` bounded above), by Hosking et al. (1985): with
        :math:`\\tau_3 = \\lambda_3/\\lambda_2`, :math:`c = 2/(3 + \\tau_3) - \\ln 2/\\ln 3`,
        :math:`k = 7.8590 c + 2.9554 c^2`,
        :math:`\\alpha = \\lambda_2 k / ((1 - 2^{-k})\\Gamma(1 + k))`,
        :math:`\\xi = \\lambda_1 + \\alpha(\\Gamma(1 + k) - 1)/k`.
    """
    x = np.sort(np.asarray(x, dtype=float), axis=-1)
    m = x.shape[-1]
    if m < 3:
        raise InputError(f"GEV fit needs at least 3 block maxima, got {m}")
    j = np.arange(m, dtype=float)
    b0 = x.mean(axis=-1)
    b1 = (x * (j / (m - 1))).mean(axis=-1)
    b2 = (x * (j * (j - 1) / ((m - 1) * (m - 2)))).mean(axis=-1)
    l1, l2, l3 = b0, 2 * b1 - b0, 6 * b2 - 6 * b1 + b0
    l2 = np.maximum(l2, 1e-12 * np.maximum(np.abs(l1), 1e-12))
    if shape not in ("gev", "gumbel"):
        raise InputError(f"GEV fit: shape must be 'gev' or 'gumbel', got {shape!r}")
    t3 = np.clip(l3 / l2, -0.9, 0.9)
    c = 2.0 / (3.0 + t3) - math.log(2) / math.log(3)
    k = 7.8590 * c + 2.9554 * c**2
    if shape == "gumbel":
        k = np.zeros_like(k)
    small = np.abs(k) < 1e-6
    ks = np.where(small, 1.0, k)
    from scipy.special import gamma

    g = gamma(1.0 + ks)
    alpha = np.where(small, l2 / math.log(2), l2 * ks / ((1 - 2.0**-ks) * g))
    xi = np.where(small, l1 - 0.5772156649015329 * alpha, l1 + alpha * (g - 1) / ks)
    return np.stack([xi, alpha, k], axis=-1)


def gev_sf(x: np.ndarray | float, params: np.ndarray) -> np.ndarray:
    """Exceedance probability :math:`1 - F(x)` of the GEV (params ``(..., 3)``)."""
    p = np.asarray(params, dtype=float)
    xi, alpha, k = p[..., 0], p[..., 1], p[..., 2]
    y = (np.asarray(x, dtype=float) - xi) / alpha
    small = np.abs(k) < 1e-6
    ks = np.where(small, 1.0, k)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        base = 1.0 - ks * y
        inner = np.where(base > 0, np.power(np.maximum(base, 1e-300), 1.0 / ks), 0.0)
        inner = np.where((base <= 0) & (ks < 0), np.inf, inner)  # below the lower end point
        h = np.where(small, np.exp(-y), inner)
        sf = -np.expm1(-h)
    return np.clip(sf, 0.0, 1.0)


def gev_quantile(p_exceed: np.ndarray | float, params: np.ndarray) -> np.ndarray:
    """The level exceeded with probability ``p_exceed``: :math:`F^{-1}(1 - p)`."""
    p = np.asarray(params, dtype=float)
    xi, alpha, k = p[..., 0], p[..., 1], p[..., 2]
    y = -np.log1p(-np.asarray(p_exceed, dtype=float))  # -ln F
    small = np.abs(k) < 1e-6
    ks = np.where(small, 1.0, k)
    return np.where(small, xi - alpha * np.log(y), xi + alpha / ks * (1.0 - y**ks))


@dataclass
class FalseAlarmFit:
    """Bounds for a requested false-alarm rate and the statement behind them.

    Attributes
    ----------
    lower, upper : ndarray (n,)
        Bounds [N m].
    requested_per_hour : float
        The rate asked for.
    expected_per_hour : float
        Rate of the fitted model at the bounds (equals the request up to rounding).
    ci90_per_hour : (float, float)
        5 % and 95 % bootstrap quantiles of the expected rate at these bounds.
    block_s : float
        Block length [s]. n_blocks : int.
    params : ndarray (2n, 3)
        GEV ``(xi, alpha, k)`` per channel (upper channels first).
    min_samples : int
        Debounce the maxima were taken with.
    """

    lower: np.ndarray
    upper: np.ndarray
    requested_per_hour: float
    expected_per_hour: float
    ci90_per_hour: tuple[float, float]
    block_s: float
    n_blocks: int
    params: np.ndarray
    min_samples: int = 1
    shape: str = "gumbel"
    bootstrap: int = 0
    seed: int = 0
    notes: list[str] = field(default_factory=list)
    #: ``"combined"`` (one fit of the detector's alarm statistic) or ``"union"``
    method: str = "combined"
    #: combined: GEV ``(xi, alpha, k)`` of the standardised statistic's block maxima and
    #: the standardised level ``z`` of the bounds (``u_c = xi_c + z alpha_c``)
    combined: np.ndarray | None = None
    z: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        if self.method == "combined":
            desc = (
                f"{self.shape} fit of the block maxima of the detector's debounced alarm "
                "statistic (every channel standardised by its own block-maxima fit, "
                "then their maximum), L-moments"
            )
        else:
            desc = (
                f"{self.shape} fit of debounced block maxima (L-moments), equal share per channel"
            )
        extra: dict[str, Any] = {}
        if self.combined is not None:
            extra = {"combined_gev": self.combined.tolist(), "z": self.z}
        return {
            "method": desc,
            "kind": self.method,
            **extra,
            "shape": self.shape,
            "requested_per_hour": self.requested_per_hour,
            "expected_per_hour": self.expected_per_hour,
            "ci90_per_hour": list(self.ci90_per_hour),
            "block_s": self.block_s,
            "n_blocks": self.n_blocks,
            "min_samples": self.min_samples,
            "bootstrap": self.bootstrap,
            "seed": self.seed,
            "gev_upper": self.params[..., : self.upper.size, :].tolist(),
            "gev_lower": self.params[..., self.upper.size :, :].tolist(),
            "notes": list(self.notes),
        }


def _levels(params: np.ndarray, p_c: float) -> np.ndarray:
    """Per channel, the level whose exceedance probability summed over the phases
    (params ``(P, 2n, 3)``) is ``p_c``."""
    if params.shape[0] == 1:
        return gev_quantile(p_c, params[0])
    q = gev_quantile(p_c / params.shape[0], params)  # (P, 2n): each phase's own level
    lo, hi = q.min(axis=0), gev_quantile(p_c * 1e-3, params).max(axis=0)
    for _ in range(80):  # the summed exceedance decreases with the level
        mid = 0.5 * (lo + hi)
        above = gev_sf(mid, params).sum(axis=0) > p_c
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
    return 0.5 * (lo + hi)


def combined_statistic(x: np.ndarray, params: np.ndarray, min_samples: int = 1) -> np.ndarray:
    """The detector's alarm statistic on standardised channels (N - m + 1,).

    With bounds of the form :math:`u_c = \\xi_c + z\\,\\alpha_c` on the ``2n`` channels
    (``params[c] = (xi_c, alpha_c, .)``), a detector with a debounce of ``m`` samples
    fires when some channel is beyond its bound on ``m`` consecutive samples -- not
    necessarily the same channel (:func:`~ursafe.detection.events.detect_events`
    takes the union over the joints first). That happens exactly when the running
    minimum over ``m`` samples of :math:`y_k = \\max_c (x_{k,c} - \\xi_c)/\\alpha_c`
    exceeds ``z``; ``x`` is (N, 2n) (upper channels, then the negated lower ones).
    """
    return _debounced(_standardised_max(x, params)[:, None], min_samples)[:, 0]


def _standardised_max(x: np.ndarray, params: np.ndarray) -> np.ndarray:
    """:math:`\\max_c (x_{k,c} - \\xi_c)/\\alpha_c` per sample (N,) of ``x`` (N, 2n)."""
    p = np.asarray(params, dtype=float)
    return ((np.asarray(x, dtype=float) - p[:, 0]) / p[:, 1]).max(axis=1)


def _check_block_probability(rate_per_hour: float, block_s: float) -> float:
    """The alarm probability per block, refused when more than one alarm every other block."""
    p_block = rate_per_hour * block_s / 3600.0
    if p_block >= 0.5:
        raise InputError(
            f"false-alarm rate {rate_per_hour:g}/h is too high for blocks of {block_s:g} s "
            "(more than one alarm every other block): ask for a lower rate or shorter blocks"
        )
    return p_block


def _calibrate_combined(
    series: Sequence[np.ndarray],
    times: Sequence[np.ndarray],
    rate_per_hour: float,
    block: float | None,
    warmup: float,
    min_samples: int,
    bootstrap: int,
    seed: int,
    shape: str,
    std_params: np.ndarray,
) -> FalseAlarmFit:
    """One fit of the detector's alarm statistic (:func:`combined_statistic`)."""
    ys, ts = [], []
    for s_i, t_i in zip(series, times, strict=True):
        s_i = np.asarray(s_i, dtype=float)
        t_i = np.asarray(t_i, dtype=float)
        keep = t_i >= t_i[0] + warmup
        both = np.concatenate([s_i, -s_i], axis=1)[keep]
        if both.shape[0] < 2:
            continue
        ys.append(_standardised_max(both, std_params)[:, None])
        ts.append(t_i[keep])
    mx, block_s = block_maxima(ys, ts, block, 0.0, min_samples)
    mx = mx[:, :1]  # the statistic's upper channel (its negation is not a bound)
    nb = mx.shape[0]
    p_block = _check_block_probability(rate_per_hour, block_s)
    theta = gev_fit(mx[:, 0], shape)  # (3,)
    z = float(gev_quantile(p_block, theta))
    levels = std_params[:, 0] + z * std_params[:, 1]
    n = levels.size // 2
    notes = []
    if p_block < 1.0 / nb:
        notes.append(
            f"extrapolated: the bounds are exceeded once in {1 / p_block:.0f} blocks, the data "
            f"hold {nb}"
        )
    lo_ci, hi_ci = _bootstrap_interval(
        nb, bootstrap, seed, lambda idx: gev_sf(z, gev_fit(mx[idx, 0], shape)) * 3600.0 / block_s
    )
    expected = float(gev_sf(z, theta) * 3600.0 / block_s)
    return FalseAlarmFit(
        lower=-levels[n:],
        upper=levels[:n],
        requested_per_hour=float(rate_per_hour),
        expected_per_hour=expected,
        ci90_per_hour=(lo_ci, hi_ci),
        block_s=block_s,
        n_blocks=nb,
        params=std_params,
        min_samples=int(min_samples),
        shape=shape,
        bootstrap=int(bootstrap),
        seed=int(seed),
        notes=notes,
        method="combined",
        combined=theta,
        z=z,
    )


def _bootstrap_interval(
    n_blocks: int, resamples: int, seed: int, rates: Callable[[np.ndarray], np.ndarray]
) -> tuple[float, float]:
    """5 % and 95 % quantiles of ``rates(idx)`` over ``resamples`` bootstrap resamples of
    the blocks (``idx``: (resamples, n_blocks) block indices, the same resampled blocks
    for every channel); NaNs without resamples."""
    if resamples <= 0:
        return float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, n_blocks, size=(resamples, n_blocks))
    lo, hi = np.quantile(rates(idx), [0.05, 0.95])
    return float(lo), float(hi)


def calibrate_bounds(
    series: Sequence[np.ndarray],
    times: Sequence[np.ndarray],
    rate_per_hour: float,
    block: float | None = None,
    warmup: float = 0.0,
    min_samples: int = 1,
    bootstrap: int = 200,
    seed: int = 0,
    shape: str = "gumbel",
    phases: int = 1,
    method: str = "auto",
) -> FalseAlarmFit:
    """Bounds for a false-alarm rate (see the module docstring).

    Parameters
    ----------
    series, times : collision-free estimates (N, n) and time stamps, one per run.
    rate_per_hour : requested false-alarm rate [1/h] (:func:`parse_rate`).
    block : block length [s] (None: one block per run).
    warmup : seconds skipped per run. min_samples : the detector's debounce.
    bootstrap : resamples for the rate's uncertainty (0: none). seed : their seed.
    shape : ``"gumbel"`` (default: light-tailed residual, k = 0) or ``"gev"`` (fit k).
    phases : sub-blocks per block (``block`` = the task period): each phase of the task
        gets its own fit from the same phase of every block (identically distributed
        across periods), and each channel's bound is the level whose summed exceedance
        over the phases is its share (found by bisection). 1 = one fit per channel.
        Needs ``method = "union"``.
    method : ``"combined"``: the detector's own alarm statistic, one fit for all
        channels together (:func:`combined_statistic`); ``"union"``: one fit per
        channel, the block probability shared equally among the channels; ``"auto"``
        (default): combined with one phase, union with several.

    Returns
    -------
    FalseAlarmFit

    Raises
    ------
    InputError
        Fewer than 10 blocks, or a rate too high for the block length.
    """
    if not (math.isfinite(rate_per_hour) and rate_per_hour > 0):
        raise InputError(f"false-alarm rate must be > 0 per hour, got {rate_per_hour}")
    if not (isinstance(phases, int) and phases >= 1):
        raise InputError(f"false-alarm fit: phases must be an integer >= 1, got {phases!r}")
    if phases > 1 and block is None:
        raise InputError("false-alarm fit: phases > 1 needs a block length (the task period)")
    if method == "auto":
        method = "combined" if phases == 1 else "union"
    if method not in ("combined", "union"):
        raise InputError(
            f"false-alarm fit: method must be 'auto', 'combined' or 'union', got {method!r}"
        )
    if phases > 1 and method != "union":
        raise InputError("false-alarm fit: phases > 1 needs method = 'union'")
    parts = []
    block_s = 0.0
    for s_i, t_i in zip(series, times, strict=True):  # sub-blocks: whole blocks per run
        mx, sub = block_maxima([s_i], [t_i], None if block is None else block / phases,
                               warmup, min_samples)  # fmt: skip
        k = (mx.shape[0] // phases) * phases
        if k:
            parts.append(mx[:k].reshape(k // phases, phases, -1))
            block_s = sub * phases
    maxima = np.concatenate(parts, axis=0) if parts else np.zeros((0, phases, 0))
    nb = maxima.shape[0]
    if nb < MIN_BLOCKS:
        span = sum(float(np.ptp(np.asarray(t))) for t in times)
        raise InputError(
            f"false-alarm thresholds need at least {MIN_BLOCKS} blocks of collision-free "
            f"data, got {nb} ({span:.0f} s in {len(series)} log(s)); give more runs of the "
            "task or cut them into blocks (--block SECONDS, e.g. the task period)"
        )
    n2 = maxima.shape[2]
    n = n2 // 2
    p_block = rate_per_hour * block_s / 3600.0
    p_c = p_block / n2
    if p_c >= 0.5:
        raise InputError(
            f"false-alarm rate {rate_per_hour:g}/h is too high for blocks of {block_s:g} s "
            "(more than one alarm every other block): ask for a lower rate or shorter blocks"
        )
    params = gev_fit(np.moveaxis(maxima, 0, -1), shape)  # (P, 2n, 3)
    if method == "combined":
        return _calibrate_combined(series, times, rate_per_hour, block, warmup, min_samples,
                                   bootstrap, seed, shape, params[0])  # fmt: skip
    levels = _levels(params, p_c)
    notes = []
    tail = 1.0 / nb
    if p_c < tail:
        notes.append(
            f"extrapolated: each channel's bound is exceeded once in {1 / p_c:.0f} blocks, "
            f"the data hold {nb}"
        )

    def union_rates(idx: np.ndarray) -> np.ndarray:
        boot = gev_fit(np.moveaxis(maxima[idx], 1, -1), shape)  # (B, P, 2n, 3)
        return np.asarray(gev_sf(levels, boot).sum(axis=(-1, -2)) * 3600.0 / block_s)

    lo_ci, hi_ci = _bootstrap_interval(nb, bootstrap, seed, union_rates)
    expected = float(gev_sf(levels, params).sum() * 3600.0 / block_s)
    if phases == 1:
        params = params[0]
    return FalseAlarmFit(
        method="union",
        lower=-levels[n:],
        upper=levels[:n],
        requested_per_hour=float(rate_per_hour),
        expected_per_hour=expected,
        ci90_per_hour=(lo_ci, hi_ci),
        block_s=block_s,
        n_blocks=nb,
        params=params,
        min_samples=int(min_samples),
        shape=shape,
        bootstrap=int(bootstrap),
        seed=int(seed),
        notes=notes,
    )
