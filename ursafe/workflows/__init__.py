"""The multi-stage runs: each takes its inputs as arguments and writes one output folder.

* :mod:`~ursafe.workflows.identify` -- ``ursafe identify``: the seven identification
  steps (paper §2.1), report in :mod:`~ursafe.workflows.identify_report`;
* :mod:`~ursafe.workflows.run` -- ``ursafe run``: identification, thresholds and
  detection on simulated collisions, report in :mod:`~ursafe.workflows.run_report`;
* :mod:`~ursafe.workflows.reproduce` and :mod:`~ursafe.workflows.reproduce_real` --
  ``ursafe reproduce`` / ``ursafe reproduce-real``: the paper's figures and tables
  (analysis in :mod:`~ursafe.workflows.case_study`, figures in
  :mod:`~ursafe.workflows.figures`, Markdown in :mod:`~ursafe.workflows.reproduce_report`,
  the paper's published values in :mod:`~ursafe.workflows.paper`);
* :mod:`~ursafe.workflows.evaluate` -- ``ursafe evaluate``: the Monte Carlo collision
  campaign on the simulator (its plan in :mod:`ursafe.detection.campaign_plan`), results,
  report and plots in :mod:`~ursafe.workflows.evaluate_report`;
* :mod:`~ursafe.workflows.fleet_sim` -- ``ursafe simulate-fleet``: a synthetic fleet
  (simulated arms, each with its logs, ``model.json`` and ``thresholds.json``).

Shared file resolution and Markdown helpers are in :mod:`~ursafe.workflows.common`.
No workflow reads an environment variable: the folder of recorded logs is the
``data_dir`` argument (the CLI's ``--data``, see :func:`~ursafe.workflows.common.data_folder`).
Every run is all-or-nothing (:func:`ursafe.io.staged`).
"""

from ursafe.workflows.evaluate import run_campaign
from ursafe.workflows.identify import IdentifyResult, run_identify
from ursafe.workflows.identify_experiment import truth_model
from ursafe.workflows.reproduce import ReproduceResult
from ursafe.workflows.run import DetectionResult, run_all, run_detection

# ``reproduce`` and ``reproduce_real`` are both a module and its function: import them
# from their modules (``from ursafe.workflows.reproduce import reproduce``).
__all__ = [
    "DetectionResult",
    "IdentifyResult",
    "ReproduceResult",
    "run_all",
    "run_campaign",
    "run_detection",
    "run_identify",
    "truth_model",
]
