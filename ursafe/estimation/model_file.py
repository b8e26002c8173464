"""The identified model: ``model.json`` (named standard parameters, gains, base estimates).

:class:`IdentifiedModel` is the only reader (:func:`load_model`) and writer
(:meth:`IdentifiedModel.save`) of the file; the identification writes it and every
later stage (validation, friction fit, thresholds, detection, export) reads it here.

Format ``ursafe-model/1`` (documented in docs/formats.md)::

    {"schema": "ursafe-model/1", "robot": "ur10e", "urdf": "...", "method": "pc",
     "pi": [84 standard parameters, paper Eq. 3 order],
     "drive_gains": [6], "drive_gains_std": [6],
     "links": [{"link": 1, "Ixx": .., ..., "m": ..}, ...],
     "rotor_inertia": [6], "friction": [{"fv":..,"fc":..,"f0":..}, ...],
     "friction_eps": null or eps,
     "base": {"seed": 0, "n_samples": 50, "idx_base": [...], "names": [...],
              "values": [...], "std": [...]},
     "cond": .., "consistency": [...], "provenance": {...},
     "extra": {..., "friction_model": {...}, ...}}

``friction_eps``: the Coulomb smoothing ``tanh(qd / friction_eps)`` the model was
identified with; ``null`` means ``sign(qd)`` (the library's one convention for "use
the sign"; a ``0`` on disk or in a config is read as the sign too). The optional
``extra.friction_model`` block is the nonlinear friction
(:class:`ursafe.model.friction.FrictionModel`) replacing the linear one of ``pi``.

A relative ``urdf`` is looked up next to ``model.json``, then in the working
directory, then in the project's ``configs/``; an absolute one written on another
machine falls back to the project's copy of the same name; ``null`` means the
project's default URDF.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ursafe.errors import InputError
from ursafe.io import read_json, write_json
from ursafe.model.friction import FrictionModel
from ursafe.model.symbolic import EXTRA_NAMES, PARAMS_PER_LINK, RIGID_NAMES

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.settings import Settings

SCHEMA = "ursafe-model/1"
#: key of the nonlinear friction block inside ``extra``
FRICTION_MODEL_KEY = "friction_model"
#: the ``extra`` key the block is written before (where the identification puts it)
_FRICTION_MODEL_BEFORE = "friction_transition"


@dataclass
class IdentifiedModel:
    """An identified dynamic model (result of ``ursafe estimate``).

    ``friction_eps`` is None for ``sign(qd)``, else the width of ``tanh(qd/eps)``;
    ``friction_model`` is the nonlinear friction or None (the linear friction of
    ``pi``); ``robot_type`` the robot the model is of (``"ur10e"``...), ``urdf`` the
    URDF as the file records it, ``tip`` the URDF link the chain ends at when not the
    URDF's default tip; ``path`` the file the model was read from (not written).
    """

    pi: np.ndarray
    drive_gains: np.ndarray
    method: str
    drive_gains_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pi_b: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pi_b_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    base_seed: int = 0
    base_samples: int = 50
    idx_base: list[int] = field(default_factory=list)
    base_names: list[str] = field(default_factory=list)
    cond: float = float("nan")
    friction_eps: float | None = None
    urdf: str | None = None
    robot_type: str = "ur10e"
    tip: str | None = None
    consistency: list[dict[str, Any]] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    friction_model: FrictionModel | None = None
    path: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        fm = self.friction_model
        if fm is not None and fm.n != self.n:
            raise InputError(f"friction model has {fm.n} joints, the model {self.n}")

    @property
    def n(self) -> int:
        return len(self.drive_gains)

    @property
    def where(self) -> str:
        """The file the model was read from, for messages."""
        return str(self.path) if self.path is not None else "model"

    # ----- the file -------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        n = self.n
        links, fr = [], []
        for i in range(n):
            b = PARAMS_PER_LINK * i
            d: dict[str, float] = {"link": i + 1}
            d.update({k: float(self.pi[b + j]) for j, k in enumerate(RIGID_NAMES)})
            links.append(d)
            fr.append({k: float(self.pi[b + 11 + j]) for j, k in enumerate(EXTRA_NAMES[1:])})
        extra = self._extra_dict()
        return {
            "schema": SCHEMA,
            "robot": self.robot_type,
            "urdf": self.urdf,
            **({"tip": self.tip} if self.tip else {}),
            "method": self.method,
            "pi": self.pi,
            "drive_gains": self.drive_gains,
            "drive_gains_std": self.drive_gains_std,
            "links": links,
            "rotor_inertia": [float(self.pi[PARAMS_PER_LINK * i + 10]) for i in range(n)],
            "friction": fr,
            "friction_eps": self.friction_eps,
            "base": {
                "seed": self.base_seed,
                "n_samples": self.base_samples,
                "idx_base": self.idx_base,
                "names": self.base_names,
                "values": self.pi_b,
                "std": self.pi_b_std,
            },
            "cond": self.cond,
            "consistency": self.consistency,
            "provenance": self.provenance,
            **({"extra": extra} if extra else {}),
        }

    def _extra_dict(self) -> dict[str, Any]:
        """``extra`` as written: the friction block before ``friction_transition``
        (where the identification puts it), else last."""
        if self.friction_model is None:
            return dict(self.extra)
        block = self.friction_model.to_dict()
        out: dict[str, Any] = {}
        for k, v in self.extra.items():
            if k == _FRICTION_MODEL_BEFORE:
                out[FRICTION_MODEL_KEY] = block
            out[k] = v
        out.setdefault(FRICTION_MODEL_KEY, block)
        return out

    def save(self, path: str | os.PathLike[str]) -> None:
        write_json(path, self.to_dict())

    def with_friction_model(self, fm: FrictionModel | None) -> IdentifiedModel:
        """A copy of the model with the nonlinear friction ``fm`` (None: linear friction).

        The copy owns its own ``extra``, ``provenance`` and friction model (``fm`` is
        copied), so changing one leaves the other as it was.
        """
        out = copy.copy(self)
        out.extra = dict(self.extra)
        out.provenance = dict(self.provenance)
        if fm is not None and fm.n != self.n:
            raise InputError(f"friction model has {fm.n} joints, the model {self.n}")
        out.friction_model = copy.deepcopy(fm)
        return out

    # ----- what the model gives -------------------------------------------
    def resolved_urdf(self) -> Path | None:
        """The URDF file of the model (None: the project's default URDF).

        Raises :class:`InputError` naming the places looked in when it is not found.
        """
        value = self.urdf
        if value is None:
            return None
        from ursafe.config import CONFIG_DIR

        u = Path(value)
        if u.is_absolute():  # written on another machine: fall back to the project's copy
            candidates = [u, CONFIG_DIR / u.name]
        else:
            here = self.path.parent if self.path is not None else Path.cwd()
            candidates = [here / u, Path.cwd() / u, CONFIG_DIR / u, CONFIG_DIR / u.name]
        for c in candidates:
            if c.is_file():
                return c
        raise InputError(
            f"{self.where}: URDF {value!r} not found (looked in {', '.join(map(str, candidates))})"
        )

    def robot(self) -> Any:
        """The :class:`~ursafe.model.robot.Robot` of the model's URDF (and tip).

        Raises :class:`InputError` when the URDF is not found or ``pi`` (Eq. 3, 14
        values per joint) and the drive gains do not fit its chain.
        """
        from ursafe.model import load_robot

        urdf = self.resolved_urdf()
        robot = load_robot(urdf, tip=self.tip)
        if int(robot.n_params) != self.pi.size or int(robot.n) != self.n:
            raise InputError(
                f"{self.where}: {self.pi.size} parameters / {self.n} gains do not fit "
                f"the robot of {urdf or 'the default URDF'} ({robot.n_params} / {robot.n})"
            )
        return robot

    def dynamics(self, friction_eps: float | None | Literal["model"] = "model") -> Any:
        """The observers' :class:`~ursafe.observers.RobotDynamics` of the model.

        ``friction_eps``: the Coulomb smoothing of the linear friction, ``"model"``
        (default) for the model's own, None (or 0) for ``sign(qd)``. A model with a
        nonlinear ``friction_model`` gives the observers that friction instead.
        """
        from ursafe.observers import RobotDynamics

        eps = self.friction_eps if friction_eps == "model" else friction_eps
        return RobotDynamics(
            self.robot(), self.pi, friction_eps=eps, friction_model=self.friction_model
        )

    def check_log_robot(self, log: Log, where: str) -> None:
        """Refuse a log recorded on another robot type than the model's (both recorded).

        ``model.json`` and every ``ursafe-log/1`` file name their robot (``"ur10e"``...);
        replaying one robot's log through another robot's model gives plausible-looking
        nonsense, so it is an error (exit 4) naming both.
        """
        lrobot = getattr(log, "robot", None)
        mrobot = self.robot_type
        if mrobot and lrobot and str(lrobot).lower() != mrobot.lower():
            raise InputError(
                f"{where}: recorded on a {lrobot!r}, but the model {self.where} is of a "
                f"{mrobot!r}; use the model of the robot the log was recorded on"
            )

    def observer_friction_eps(
        self, config: Settings | None, cli: float | None = None
    ) -> float | None:
        """The Coulomb smoothing the observers use, in one place for every command.

        Precedence: ``cli`` (``--friction-eps``; 0 = sign) > the model's
        ``friction_eps`` (the model was identified with tanh(qd/eps)) >
        ``[observers] friction_eps`` of the config (the smoothing for models identified
        with sign(qd); 0 = sign). Returns None for sign(qd).
        """
        if cli is not None:
            if not np.isfinite(cli) or cli < 0:
                raise InputError(f"--friction-eps must be >= 0, got {cli}")
            return float(cli) or None
        if self.friction_eps:
            return float(self.friction_eps)
        if config is None:
            return None
        return float(config.observers.friction_eps) or None


#: Estimation methods whose result is physically consistent by construction (Eq. 7-8
#: LMIs, J, fv, fc >= 0); a file claiming one of them is checked on reading.
CONSISTENT_METHODS = frozenset({"pc"})
#: Round-off allowed on those constraints (the SDP meets them to ~1e-9).
CONSISTENCY_TOL = 1e-6


#: Plausibility of a model file's numbers (units of Eq. 3: kg, kg m, kg m^2, N m s/rad,
#: N m; N m/A): far beyond any industrial arm, so they only catch corruption.
MAX_PARAM = 1e5
MAX_DRIVE_GAIN = 1e4


def load_model(path: str | os.PathLike[str]) -> IdentifiedModel:
    """Read and check ``model.json`` (no robot is loaded: see :meth:`IdentifiedModel.robot`).

    Raises
    ------
    InputError
        Missing file, invalid JSON, unknown schema, missing or malformed ``pi`` /
        ``drive_gains`` (``pi`` must hold 14 values per drive gain), a non-positive or
        implausible drive gain or parameter, a bad ``friction_eps``, ``urdf``, ``tip``
        or ``friction_model``, or a ``pc`` model that is not physically consistent.
    """
    p = Path(path)
    d = read_json(p, "model file")
    if not isinstance(d, dict):
        raise InputError(f"{p}: not a model file (expected a JSON object)")
    if d.get("schema", SCHEMA) != SCHEMA:
        raise InputError(f"{p}: unknown model schema {d.get('schema')!r} (expected {SCHEMA!r})")
    for key in ("pi", "drive_gains"):
        if key not in d:
            raise InputError(f"{p}: model file lacks {key!r}")
    try:
        pi = np.asarray(d["pi"], dtype=float)
        gains = np.asarray(d["drive_gains"], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{p}: 'pi' and 'drive_gains' must be lists of numbers") from None
    if gains.ndim != 1 or pi.shape != (PARAMS_PER_LINK * gains.size,):
        raise InputError(
            f"{p}: 'pi' has shape {pi.shape}, expected ({PARAMS_PER_LINK * gains.size},)"
            f" for {gains.size} drive gains"
        )
    if not (np.all(np.isfinite(pi)) and np.all(np.isfinite(gains))):
        raise InputError(f"{p}: non-finite values in 'pi' or 'drive_gains'")
    big = np.flatnonzero(np.abs(pi) > MAX_PARAM)
    if big.size:
        k = int(big[0])
        raise InputError(
            f"{p}: parameter {k} (link {k // PARAMS_PER_LINK + 1}, entry "
            f"{k % PARAMS_PER_LINK + 1} of Eq. 3) is {pi[k]:.4g}, beyond +-{MAX_PARAM:g}: "
            "not a robot's parameter (an identification from corrupted data?)"
        )
    if np.any(gains > MAX_DRIVE_GAIN):
        raise InputError(
            f"{p}: drive gains {gains.tolist()} beyond {MAX_DRIVE_GAIN:g} N m/A are implausible"
        )
    if np.any(gains <= 0):
        raise InputError(f"{p}: drive gains must be > 0, got {gains.tolist()}")
    eps = d.get("friction_eps")
    if eps is not None:
        try:
            eps = float(eps)
        except (TypeError, ValueError):
            raise InputError(f"{p}: 'friction_eps' must be a number or null") from None
        if not np.isfinite(eps) or eps < 0:
            raise InputError(f"{p}: 'friction_eps' must be >= 0, got {eps}")
        eps = eps or None
    urdf = d.get("urdf")
    if urdf is not None and (not isinstance(urdf, str) or not urdf):
        raise InputError(f"{p}: 'urdf' must be a path or null, got {urdf!r}")
    method = str(d.get("method", "unknown"))
    if method.split("+")[0] in CONSISTENT_METHODS:
        from ursafe.estimation.consistency import consistency_report

        n = gains.size
        if pi.size == 14 * n:
            problems = []
            kind = str((d.get("provenance") or {}).get("consistency") or "physical")
            eq, key = ("7", "min_eig_eq7") if kind == "semi-physical" else ("8", "min_eig_eq8")
            for r in consistency_report(pi, n):
                bad = [f"{k} = {r[k]:.4g}" for k in ("J", "fv", "fc") if r[k] < -CONSISTENCY_TOL]
                if r[key] < -CONSISTENCY_TOL:
                    bad.insert(0, f"an Eq. {eq} eigenvalue {r[key]:.4g}")
                if bad:
                    problems.append(f"link {r['link']} has {', '.join(bad)}")
            if problems:
                raise InputError(
                    f"{p}: method {method!r} promises physically consistent parameters, but "
                    f"{'; '.join(problems)} (a negative mass or inertia, or negative friction): "
                    "the file was altered or corrupted"
                )
    tip = d.get("tip")
    if tip is not None and (not isinstance(tip, str) or not tip):
        raise InputError(f"{p}: 'tip' must be a link name or absent, got {tip!r}")
    base = d.get("base") or {}
    extra = dict(d.get("extra") or {})
    block = extra.pop(FRICTION_MODEL_KEY, None)
    try:
        fm = None if block is None else FrictionModel.from_dict(block)
        if fm is not None and fm.n != gains.size:
            raise InputError(f"friction_model: {fm.n} joints, but the model has {gains.size}")
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None
    return IdentifiedModel(
        tip=tip,
        pi=pi,
        drive_gains=gains,
        method=method,
        drive_gains_std=np.asarray(d.get("drive_gains_std") or [], dtype=float),
        pi_b=np.asarray(base.get("values") or [], dtype=float),
        pi_b_std=np.asarray(base.get("std") or [], dtype=float),
        base_seed=int(base.get("seed", 0)),
        base_samples=int(base.get("n_samples", 50)),
        idx_base=list(base.get("idx_base") or []),
        base_names=list(base.get("names") or []),
        cond=float(d.get("cond") or float("nan")),
        friction_eps=eps,
        urdf=urdf,
        robot_type=str(d.get("robot", "ur10e")),
        consistency=list(d.get("consistency") or []),
        provenance=dict(d.get("provenance") or {}),
        extra=extra,
        friction_model=fm,
        path=p,
    )


def _as_model(model: IdentifiedModel | str | os.PathLike[str]) -> IdentifiedModel:
    return model if isinstance(model, IdentifiedModel) else load_model(model)


def check_log_robot(model: IdentifiedModel | str | os.PathLike[str], log: Log, where: str) -> None:
    """:meth:`IdentifiedModel.check_log_robot` of a model or of its file."""
    _as_model(model).check_log_robot(log, where)


def resolve_friction_eps(
    model: IdentifiedModel | str | os.PathLike[str],
    config: Settings | None,
    cli: float | None = None,
) -> float | None:
    """:meth:`IdentifiedModel.observer_friction_eps` of a model or of its file (None: sign)."""
    return _as_model(model).observer_friction_eps(config, cli)
