"""A fair comparison: six designs tuned by one procedure on the ideal and a realistic rig.

``pmctl.studies.comparison.designs`` defines the designs, the procedure's settings
and the committed gains file (``pmctl tune`` regenerates an entry of it);
``pmctl.studies.comparison.study`` scores the tuned designs on fresh plants with
bootstrap intervals and maps where they stay stable; figures 15-17
(``pmctl figures --only 15,16,17``, :mod:`pmctl.paper.comparison`) draw the result.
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
from .study import (
    BOOTSTRAP_RESAMPLES,
    SCORING_PLANTS,
    STABILITY_CRITERION,
    DesignScores,
    bootstrap,
    over_plants,
    paired_ratio,
    score_design,
    score_study,
    stability_region,
)

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "DESIGNS",
    "SCORING_PLANTS",
    "STABILITY_CRITERION",
    "STUDY_SETTINGS",
    "Design",
    "DesignScores",
    "bootstrap",
    "load_tuned_gains",
    "over_plants",
    "paired_ratio",
    "save_entry",
    "score_design",
    "score_study",
    "stability_region",
    "tune_design",
    "tuned_entry",
]
