"""Processing (paper §3.2): zero-phase low-pass of velocities and currents,
accelerations, trimming; the processed signals the estimation and validation read.

>>> from ursafe.processing import ProcessingConfig, process, signals
>>> sig = signals(process(raw_log, ProcessingConfig()))
"""

from ursafe.processing.filtering import ProcessingConfig, Signals, lowpass, process, signals
from ursafe.processing.load import is_processed, load_processed, load_signals, load_signals_rows

__all__ = [
    "ProcessingConfig",
    "Signals",
    "is_processed",
    "load_processed",
    "load_signals",
    "load_signals_rows",
    "lowpass",
    "process",
    "signals",
]
