"""The scipy script a user would write, end to end: ``python -m benchmarks.scipy_baseline S.json -o E.json``.

Reads a Session document, fits the 42 parameters with
``scipy.optimize.least_squares(loss="huber")`` on whitened pose residuals with
the analytic Jacobian (:func:`benchmarks.baselines.scipy_huber`: residuals and
Jacobian from one FK per evaluation, FK warm-started), and writes the estimate.
``subcal bench speed`` times it against ``subcal calibrate`` on the same file.
"""

from __future__ import annotations

import argparse
import json

from benchmarks.baselines import scipy_huber
from kinematics.geometry import PARAMETER_NAMES
from kinematics.session import Session


def main() -> int:
    """Fit and write ``{"parameters": [{name, value}], "converged", "evaluations"}``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.scipy_baseline")
    parser.add_argument("session")
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args()
    with open(args.session) as fh:
        session = Session.from_dict(json.load(fh))
    fit = scipy_huber(session)
    doc = {
        "parameters": [{"name": n, "value": float(v)} for n, v in zip(PARAMETER_NAMES, fit.theta, strict=True)],
        "converged": fit.converged,
        "evaluations": fit.iterations,
    }
    with open(args.output, "w") as fh:
        json.dump(doc, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
