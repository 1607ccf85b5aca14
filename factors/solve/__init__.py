"""The batch calibration pipeline (``pipeline.calibrate``): input checks, robust weights, the one
Gauss-Newton/IRLS kernel, GTSAM LM on the kept set, covariance, identifiability, learned noise and
the quality gate; and the scoring fit of a ``terms: auto`` candidate (``candidate``).

Units: mm and rad inside, mm and deg in the Result."""
