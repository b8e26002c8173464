"""A fake UR controller: an RTDE server (port 30004) and a Dashboard server (port 29999)
replaying a log at its own timing, for tests and for trying ``ursafe monitor`` without
a robot.

The RTDE side speaks the protocol of UR's "Real-Time Data Exchange (RTDE) Guide",
protocol version 2: every packet is a big-endian header ``uint16 size`` (header
included) + ``uint8 type``, then the payload. Packets, the RTDE types and data
packages are written with :mod:`ursafe.live.rtde_codec`, the codec ursafe's own RTDE
client reads them with.

===========  ==================================================  ==========================
type         client request                                      reply
===========  ==================================================  ==========================
``V`` (86)   request protocol version (uint16)                   uint8 accepted
``v`` (118)  get controller version                              4 x uint32 (major, minor,
                                                                 bugfix, build)
``O`` (79)   output setup: double frequency, names comma-sep.    uint8 recipe id + types
``I`` (73)   input setup: names comma-separated                  uint8 recipe id + types
``S`` (83)   start                                               uint8 accepted
``P`` (80)   pause                                               uint8 accepted
``M`` (77)   text message                                        (none)
``U`` (85)   input data package: uint8 recipe id + the values    (none)
===========  ==================================================  ==========================

**Inputs.** An input recipe (``I``) may name the general-purpose input registers
UR's guide documents for RTDE clients: ``input_bit_register_X`` (BOOL, X = 64..127),
``input_bit_registers0_to_31`` and ``input_bit_registers32_to_63`` (UINT32),
``input_int_register_X`` (INT32, X = 0..47) and ``input_double_register_X`` (DOUBLE,
X = 0..47). Another name is answered ``NOT_FOUND``; a register another connection's
recipe holds, or one of ``inputs_in_use`` (what a fieldbus would hold), ``IN_USE``;
either way the reply's recipe id is 0 and nothing is set up. A recipe accepted gets
id 2, 3, ... (the output recipe is 1) and its registers stay held until the
connection closes. Each input data package received is recorded in
:attr:`FakeController.received_inputs` as ``(sample_k, timestamp, name, value)`` per
variable: ``sample_k`` is the log index of the last data package the fake had sent
when the input arrived (-1 before the first) and ``timestamp`` the controller time
stamp it carried, so the input takes effect on the controller from the cycle after
``sample_k``; :attr:`FakeController.inputs` holds each register's current value (what
``read_input_boolean_register`` would read). A package of an unknown recipe id or of
the wrong length is counted (:attr:`FakeStats.bad_inputs`) and ignored.

Once started, data packages ``U`` + uint8 recipe id + the recipe's values are sent
at the log's timing: sample ``k`` leaves ``t_k - t_0`` seconds (divided by ``speed``)
after the first start, its ``timestamp`` field is the log's ``t_k``. The timeline is
the controller's, not the connection's: a client that reconnects gets the sample due
now, and the samples due while it was away are gone (as on a real controller). A recipe asked at a
frequency below the log's rate gets every ``round(rate / frequency)``-th sample (the
controller's decimation). Variables the log does not hold are sent as zeros (robot
and safety mode as running / normal, every joint mode as running); names the fake
does not know are answered ``NOT_FOUND``, as the controller does. The payload is the
log's: ``payload`` its ``payload_mass``, ``payload_cog`` its ``payload_com``
attribute (JSON list of 3), ``payload_inertia`` its ``payload_inertia`` attribute
(JSON 3x3, or UR's 6 values ``Ixx Iyy Izz Ixy Ixz Iyz``, sent as those 6);
``joint_temperatures`` is the log's ``joint_temperature`` dataset ((N, 6), deg C),
``actual_current_window`` and ``actual_current_as_torque`` its extras of those names
((N, 6)), each ``NOT_FOUND`` for a log without it (:data:`FROM_LOG`).

**Fault modes** (``fault=``, ``ursafe fake-robot --fault MODE``), each happening once,
when ``fault_at`` samples have been sent in all (``garbage`` with ``fault_at = 0``: on
every connection, instead of the handshake's replies -- a server that is no RTDE
controller):

==================  =====================================================================
``stall``           stop sending for ``fault_seconds`` (default: for good), the socket
                    stays open (a half-open connection); the controller's time goes on
``mid-packet``      send the first half of the next data package, then nothing more on
                    this connection (socket open); a new connection streams normally
``clock-jump``      the time stamps go back by ``fault_seconds`` (default: to the log's
                    first time stamp) without a disconnection: a controller restart
``nan``, ``inf``    one data package whose ``actual_current`` of joint 1 is NaN / +inf
``implausible``     one data package whose ``actual_current`` of joint 1 is 1e6 A
``malformed-size``  one packet header whose size field is 2 (< 3, the header's own
                    size), then the stream goes on
``garbage``         random bytes (``seed``) instead of packets, ``fault_seconds`` long
                    (default: for good), then the stream goes on (a client that lost
                    its place in the stream must reconnect)
``drop``            the next data package (``fault_seconds`` of them, default one) is
                    not sent, the stream goes on: packets lost, as the time stamps say
==================  =====================================================================

:attr:`FakeController.fault_done` is set once the fault happened, and
:attr:`FakeController.fault_sample` / :attr:`FakeController.fault_ts` say at which
sample of the log and which controller time stamp.

ur_rtde has no port option (it always connects to 30004), so each fake listens on
its own loopback address of ``127.0.0.0/8`` (``127.0.0.2``, ``127.0.0.3``, ...).

The Dashboard side answers the text commands ur_rtde's ``DashboardClient`` sends
(``get robot model``, ``get serial number``, ``PolyscopeVersion``, ``robotmode``,
``safetystatus``, ...) enough for the monitor's start-up check; it cannot run UR's
control script, so it cannot test a protective stop.

>>> with FakeController(log, host="127.0.0.5") as fake:   # doctest: +SKIP
...     fake.wait_started(5.0)
"""

from ursafe.live.rtde_codec import PROTOCOL_VERSION, TYPES, pack_packet
from ursafe.testing.fake_rtde.constants import (
    DASHBOARD_PORT,
    FAULTS,
    FROM_LOG,
    LOG_FIELDS,
    RTDE_PORT,
    RTDE_TYPES,
    FakeStats,
    input_type,
    robot_model_name,
    wait_listening,
)
from ursafe.testing.fake_rtde.controller import FakeController

__all__ = [
    "DASHBOARD_PORT",
    "FAULTS",
    "FROM_LOG",
    "LOG_FIELDS",
    "PROTOCOL_VERSION",
    "RTDE_PORT",
    "RTDE_TYPES",
    "TYPES",
    "FakeController",
    "FakeStats",
    "input_type",
    "pack_packet",
    "robot_model_name",
    "wait_listening",
]
