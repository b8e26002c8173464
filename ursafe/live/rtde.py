"""The RTDE client: a thin wrapper over ``ur_rtde`` (optional extra ``ursafe[robot]``).

``ur_rtde``'s ``RTDEReceiveInterface(host, frequency, variables)`` connects to the
controller's RTDE port 30004, negotiates protocol version 2, sets up an output
recipe of ``variables`` at ``frequency`` Hz (500 Hz on e-Series) and receives in a
background thread; its getters return the *latest* sample. :class:`RTDESource`
reads one consistent sample (time stamp read before and after the values: a sample
that changed in between is read again) and tells whether the connection is alive.

The robot's type is not part of RTDE: :func:`dashboard_robot_model` asks the
Dashboard server (port 29999, ``get robot model``) through ur_rtde's
``DashboardClient``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = [
    "OPTIONAL_FIELDS",
    "OPTIONAL_VARIABLES",
    "RTDE_VARIABLES",
    "RTDESource",
    "RobotCheck",
    "check_robot_model",
    "dashboard_robot_model",
    "require_ur_rtde",
]

#: RTDE output variables the monitor and the recorder subscribe to.
RTDE_VARIABLES = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_current",
    "target_current",
    "target_moment",
    "joint_control_output",
    "robot_mode",
    "safety_mode",
    "payload",
]

#: Output variables recorded when the controller has them (its setup reply answers
#: ``NOT_FOUND`` for those it lacks): the payload's centre of gravity [m] and inertia
#: [kg m^2] as configured, the joints' temperatures [deg C], UR's own allowed deviation
#: of the current from its target [A] (``actual_current_window``: a second baseline
#: beside Eq. 38) and, on newer controllers, the current as torque [N m].
OPTIONAL_VARIABLES = [
    "payload_cog",
    "payload_inertia",
    "joint_temperatures",
    "actual_current_window",
    "actual_current_as_torque",
]

#: Optional RTDE variable -> the recording's field (:data:`~ursafe.live.recorder.
#: RECORDED_FIELDS`) for the per-joint ones.
OPTIONAL_FIELDS = {
    "joint_temperatures": "joint_temperature",
    "actual_current_window": "extra/actual_current_window",
    "actual_current_as_torque": "extra/actual_current_as_torque",
}
#: ur_rtde's getter of each (a version without the getter does not record it)
_GETTERS = {
    "joint_temperatures": "getJointTemperatures",
    "actual_current_window": "getActualCurrentWindow",
    "actual_current_as_torque": "getActualCurrentAsTorque",
}

_HINT = "pip install 'ursafe[robot]'"


def require_ur_rtde() -> Any:
    """The ``rtde_receive`` module, or an :class:`InputError` naming the extra."""
    try:
        import rtde_receive
    except ImportError:
        raise InputError(f"live RTDE needs the ur_rtde package: {_HINT}") from None
    return rtde_receive


class RTDESource:
    """Samples of a UR controller over RTDE (see the module docstring).

    Parameters
    ----------
    host : controller address. frequency : RTDE output frequency [Hz] (500 on
        e-Series, 125 on CB3). variables : RTDE output variables.
    """

    def __init__(
        self, host: str, frequency: float = 500.0, variables: list[str] | None = None
    ) -> None:
        self.host = host
        self.frequency = float(frequency)
        self.variables = list(variables or RTDE_VARIABLES)
        self.probe_timeout = 2.0
        self._got_data = False
        #: also the :data:`OPTIONAL_VARIABLES` the controller has (default variables only)
        self.optional = variables is None
        self.available: list[str] = []
        self._mod = require_ur_rtde()
        self._r: Any = None

    def connect(self) -> None:
        """Connect (raises :class:`ConnectionError` when the controller does not answer).

        ur_rtde's constructor does not return while a server sends what is not RTDE
        (and holds the GIL meanwhile: nothing else in the process runs). So the
        handshake is first tried with ursafe's own bounded client
        (:class:`~ursafe.live.rtde_socket.SocketRTDESource`, every read with a
        timeout): a server that does not answer it as a controller is a
        :class:`ConnectionError` within ``probe_timeout`` seconds, and ur_rtde is
        never given it.
        """
        self.close()
        self._got_data = False
        from ursafe.live.rtde_socket import SocketRTDESource

        probe = SocketRTDESource(self.host, self.frequency, reply_timeout=self.probe_timeout)
        probe.optional = self.optional
        try:
            probe.connect()
        except ConnectionError as exc:
            raise ConnectionError(f"not an RTDE controller answering: {exc}") from None
        finally:
            probe.close()
        self.available = list(probe.available)  # the optional variables it has
        getters = dir(self._mod.RTDEReceiveInterface)
        self.available = [v for v in self.available if v not in _GETTERS or _GETTERS[v] in getters]
        try:
            self._r = self._mod.RTDEReceiveInterface(
                self.host, self.frequency, self.variables + self.available
            )
        except RuntimeError as exc:
            raise ConnectionError(f"RTDE {self.host}:30004: {exc}") from None

    def connected(self) -> bool:
        return self._r is not None and bool(self._r.isConnected())

    def timestamp(self) -> float:
        """The latest sample's controller time stamp [s]; NaN until the first data
        package came (ur_rtde's getters then return 0 and empty vectors)."""
        if not self._got_data:
            if len(self._r.getActualQ()) == 0:
                return float("nan")
            self._got_data = True
        return float(self._r.getTimestamp())

    def read(self) -> dict[str, Any]:
        """One consistent sample: ``t``, ``q``, ``qd``, ``current``, ``current_target``,
        ``torque_target``, ``extra/...`` (arrays) -- the fields of a recording."""
        r = self._r
        for _ in range(5):
            ts = r.getTimestamp()
            s = {
                "q": np.asarray(r.getActualQ()),
                "qd": np.asarray(r.getActualQd()),
                "current": np.asarray(r.getActualCurrent()),
                "current_target": np.asarray(r.getTargetCurrent()),
                "torque_target": np.asarray(r.getTargetMoment()),
                "extra/joint_control_output": np.asarray(r.getJointControlOutput()),
                "extra/robot_mode": float(r.getRobotMode()),
                "extra/safety_mode": float(r.getSafetyMode()),
            }
            if "payload_cog" in self.available:
                s["payload_com"] = np.asarray(r.getPayloadCog())
            if "payload_inertia" in self.available:
                s["payload_inertia"] = np.asarray(r.getPayloadInertia())
            for var, name in OPTIONAL_FIELDS.items():
                if var in self.available:
                    s[name] = np.asarray(getattr(r, _GETTERS[var])())
            if r.getTimestamp() == ts:
                break
        s["t"] = float(ts)
        p = self.payload()
        if p is not None:
            s["payload_mass"] = p
        return s

    def payload(self) -> float | None:
        """The payload mass [kg] the controller is configured with (None if unknown)."""
        try:
            return float(self._r.getPayload())
        except (AttributeError, RuntimeError):
            return None

    def close(self) -> None:
        if self._r is not None:
            try:
                self._r.disconnect()
            except RuntimeError:
                pass
            self._r = None


def dashboard_robot_model(host: str, port: int = 29999, timeout_ms: int = 2000) -> str:
    """The Dashboard server's ``get robot model`` answer (e.g. ``"UR10"``).

    Raises
    ------
    ConnectionError
        The Dashboard server could not be asked (not reachable, no ur_rtde).
    """
    try:
        import dashboard_client
    except ImportError:
        raise ConnectionError(f"ur_rtde is not installed ({_HINT})") from None
    d = dashboard_client.DashboardClient(host, port)
    try:
        d.connect(timeout_ms)
        return str(d.getRobotModel()).strip()
    except RuntimeError as exc:
        raise ConnectionError(f"Dashboard {host}:{port}: {exc}") from None
    finally:
        try:
            d.disconnect()
        except RuntimeError:
            pass


@dataclass
class RobotCheck:
    """The start-up check: ``checked`` (the Dashboard answered), ``ok``, and a message."""

    checked: bool
    ok: bool
    message: str


def _size(name: str) -> str:
    """``UR10e`` / ``ur10e`` / ``UR10`` -> ``UR10`` (the Dashboard reports the size)."""
    r = name.strip().upper()
    return r[:-1] if r.startswith("UR") and r.endswith("E") else r


def check_robot_model(host: str, model_robot: str, port: int = 29999) -> RobotCheck:
    """Compare the robot's type (Dashboard) with the model's ``robot`` field."""
    try:
        answer = dashboard_robot_model(host, port)
    except ConnectionError as exc:
        return RobotCheck(False, True, f"robot type NOT checked: {exc}")
    if _size(answer) != _size(model_robot):
        return RobotCheck(
            True, False, f"the robot at {host} is a {answer}, the model is for {model_robot}"
        )
    return RobotCheck(True, True, f"robot type checked: {answer} (model {model_robot})")
