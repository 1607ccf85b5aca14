"""The Result's ``accuracy`` block: predicted command error, cross-validation refits, residual
structure tests and ``model_adequate`` (docs/estimator.md). Never changes the estimate."""
