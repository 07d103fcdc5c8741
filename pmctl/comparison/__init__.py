"""A fair comparison: six designs tuned by one procedure on the ideal and a realistic rig.

``pmctl.comparison.designs`` defines the designs, the procedure's settings
and the committed gains file (``pmctl tune`` regenerates an entry of it);
``pmctl.comparison.study`` scores the tuned designs on fresh plants with
bootstrap intervals and maps where they stay stable; figures 15-17
(``pmctl figures --only 15,16,17``) draw the result.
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
from .figures import COMPARISON_FIGURES, best_designs, fig15, fig16, fig17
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
    "COMPARISON_FIGURES",
    "DESIGNS",
    "SCORING_PLANTS",
    "STABILITY_CRITERION",
    "STUDY_SETTINGS",
    "Design",
    "DesignScores",
    "best_designs",
    "bootstrap",
    "fig15",
    "fig16",
    "fig17",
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
