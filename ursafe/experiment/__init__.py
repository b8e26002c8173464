"""Experiments and datasets (paper §2.1 step 4, §3.2): the ``ursafe-log/1`` HDF5
log, importers of real UR10e CSV logs and a simulated UR10e.

>>> from ursafe.experiment import read_log, write_log, import_csv, simulate
"""

from ursafe.experiment.collisions import Collision, parse_collision
from ursafe.experiment.importers import ImportReport, import_csv
from ursafe.experiment.log import SCHEMA, Log, read_log, validate_log, write_log
from ursafe.experiment.simulate import SimulationSettings, simulate, truth_params

__all__ = [
    "SCHEMA",
    "Collision",
    "ImportReport",
    "Log",
    "SimulationSettings",
    "import_csv",
    "parse_collision",
    "read_log",
    "simulate",
    "truth_params",
    "validate_log",
    "write_log",
]
