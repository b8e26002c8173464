"""ursafe.trajectory: excitation trajectories (paper §2.1 Eq. 4, §3.2).

Fourier series + quintic (:mod:`~ursafe.trajectory.fourier`), limit checking on a
fine grid (:mod:`~ursafe.trajectory.limits`), the JSON file format and the ``.mat``
importer (:mod:`~ursafe.trajectory.fileformat`), cond(W_b) optimisation
(:mod:`~ursafe.trajectory.optimize`), URScript export
(:mod:`~ursafe.trajectory.urscript`) and plots (:mod:`~ursafe.trajectory.plot`).

>>> from ursafe.trajectory import load_trajectory
>>> traj = load_trajectory("trajectories/N12T30.json")
>>> q, qd, qdd = traj.evaluate(t)           # each (n, 6)
>>> s = traj.sample(100.0)                  # Samples(t, q, qd, qdd), t = 0 .. T
"""

from ursafe.trajectory.fileformat import import_mat, load_trajectory, save_trajectory
from ursafe.trajectory.fourier import Samples, Trajectory
from ursafe.trajectory.limits import LimitReport, Limits, check_trajectory

__all__ = [
    "LimitReport",
    "Limits",
    "Samples",
    "Trajectory",
    "check_trajectory",
    "import_mat",
    "load_trajectory",
    "save_trajectory",
]
