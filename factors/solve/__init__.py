"""The batch calibration pipeline (``pipeline.calibrate``): input checks, robust weights, the one
Gauss-Newton/IRLS kernel, GTSAM LM on the kept set, covariance, identifiability, learned noise and
the quality gate. Units: mm and rad inside, mm and deg in the Result."""
