"""Moved: the paper's experiments live in :mod:`fdi_symbolic.servo.experiments` (their figures in
:mod:`fdi_symbolic.servo.figures`).  This module forwards the old names."""
from ._moved import forward

__getattr__ = forward(__name__, dict.fromkeys(("save_figures", "save_bank_figures", "save_robust_figure", "_mark_time",
                                               "_post_mask_ylim", "_decision_strip", "_residual_panel",
                                               "_binary_panels", "_residual_units"), "fdi_symbolic.servo.figures"),
                      default="fdi_symbolic.servo.experiments")
