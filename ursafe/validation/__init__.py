"""Validation (paper §2.1 step 7, Fig. 2): the identified model's torque and current
prediction on runs not used in the fit, per joint and pooled.

>>> from ursafe.validation import validate
>>> res = validate(robot, model, signals)      # res.rms [N m], res.rms_current [A]
"""

from ursafe.validation.friction import compare_friction
from ursafe.validation.validate import (
    ValidationResult,
    plot_validation,
    pooled,
    validate,
    validate_logs,
    validation_signals,
)

__all__ = [
    "ValidationResult",
    "compare_friction",
    "plot_validation",
    "pooled",
    "validate",
    "validate_logs",
    "validation_signals",
]
