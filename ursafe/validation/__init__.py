"""Validation (paper §2.1 step 7, Fig. 2): the identified model's torque and current
prediction on runs not used in the fit, per joint and pooled.

>>> from ursafe.validation import validate
>>> res = validate(robot, model, signals)      # res.rms [N m], res.rms_current [A]
"""

from ursafe.validation.crossval import CrossValidation, leave_one_run_out
from ursafe.validation.friction import compare_friction
from ursafe.validation.published import PublishedModel, load_published
from ursafe.validation.validate import (
    ValidationResult,
    plot_validation,
    pooled,
    validate,
    validate_logs,
    validation_signals,
)

__all__ = [
    "CrossValidation",
    "PublishedModel",
    "ValidationResult",
    "compare_friction",
    "leave_one_run_out",
    "load_published",
    "plot_validation",
    "pooled",
    "validate",
    "validate_logs",
    "validation_signals",
]
