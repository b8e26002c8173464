"""ursafe: model-based collision detection for industrial arms (first the UR10e).

The package follows the roadmap of "Practical Aspects of Model-Based Collision
Detection" (UR10e case study)::

    model -> trajectory -> experiment -> processing -> estimation -> validation
          -> observers -> detection

Each stage is a small library module; the ``ursafe`` command line is a thin
layer over it.
"""

__version__ = "0.1.0"

from ursafe.errors import UrsafeError  # noqa: E402

__all__ = ["UrsafeError", "__version__"]
