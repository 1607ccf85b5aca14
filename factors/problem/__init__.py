"""The calibration problem every stage evaluates: its interface (``core``), the base- and tracker-frame
graph builders, block-structured normal equations, and the linearisation the accuracy checks share.

Units: mm and rad inside; residuals (N, 6) in mm, per-leg Jacobians (N, 6, k)."""
