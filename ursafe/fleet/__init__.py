"""A fleet's logs replayed through ``detect``, in one process or on a Dask cluster.

:mod:`~ursafe.fleet.manifest` (the manifest), :mod:`~ursafe.fleet.replay` (what a
worker runs), :mod:`~ursafe.fleet.execute` (tasks, the Dask client),
:mod:`~ursafe.fleet.report` (the tables, summary and plot),
:mod:`~ursafe.fleet.workflow` (:func:`run_fleet`, :func:`write_fleet`).
The synthetic fleet of ``ursafe simulate-fleet`` is :mod:`ursafe.workflows.fleet_sim`.
"""

from ursafe.fleet.manifest import Manifest, read_manifest
from ursafe.fleet.replay import DetectOptions, replay_group
from ursafe.fleet.workflow import FleetSettings, run_fleet, write_fleet

__all__ = [
    "DetectOptions",
    "FleetSettings",
    "Manifest",
    "read_manifest",
    "replay_group",
    "run_fleet",
    "write_fleet",
]
