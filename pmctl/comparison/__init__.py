"""A fair comparison: six designs tuned by one procedure on the ideal and a realistic rig.

:mod:`pmctl.comparison.designs` defines the designs, the procedure's settings
and the committed gains file; ``pmctl tune`` regenerates an entry of it.
"""

from .designs import (
    DESIGNS,
    STUDY_SETTINGS,
    Design,
    load_tuned_gains,
    save_entry,
    tune_design,
    tuned_entry,
)

__all__ = ["DESIGNS", "STUDY_SETTINGS", "Design", "load_tuned_gains", "save_entry",
           "tune_design", "tuned_entry"]
