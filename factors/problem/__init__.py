"""The calibration problem every stage evaluates: its interface (``core``), the base- and tracker-frame
graph builders and the choice between them (``build``), block-structured normal equations, and the
linearisation the accuracy checks share.

Units: mm and rad inside; residuals (N, 6) in mm, per-leg Jacobians (N, 6, k)."""
