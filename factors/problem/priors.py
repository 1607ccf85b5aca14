"""The parameters' priors from the options: tolerance sigmas per group, the expansion coefficients' physics."""

from __future__ import annotations

import numpy as np

from kinematics.parameters import N_LEGS, ParameterLayout


def prior_sigmas_for(layout: ParameterLayout, options) -> np.ndarray | None:
    """(n_params,) prior 1-sigmas from the options: per group (``options.priors``), else
    ``prior_sigma_mm`` for mm parameters, ``scale_prior_sigma`` for ``ds`` and the expansion priors
    (:meth:`factors.options.CalibrationOptions.expansion_prior`) for ``ta``, ``tb``, ``tp``; ``inf`` where a
    group has no prior; None when no parameter has one (priors off). The expansion priors stay on with the
    others off: their means are physics (the materials), not tolerances. A shared column's prior is spread
    over the six legs that carry it (each sqrt(6) wider), so that the shared value has the stated one."""
    groups = options.priors.model_dump() if options.priors is not None else {}
    default_mm = np.inf if options.prior_sigma_mm is None else float(options.prior_sigma_mm)
    defaults = {
        "length_scales": np.inf if options.prior_sigma_mm is None else float(options.scale_prior_sigma),
        "thermal_per_k": options.expansion_prior("legs")[1],
    }
    sigmas = np.array([groups.get(group) or defaults.get(group, default_mm) for group in layout.groups], dtype=float)
    if layout.plates:
        for prefix, part in (("tb", "base"), ("tp", "platform")):
            sigma = groups.get("thermal_plates_per_k") or options.expansion_prior(part)[1]
            sigmas[_column_indices(layout, prefix)] = sigma * np.sqrt(N_LEGS)
    return None if np.all(np.isinf(sigmas)) else sigmas


def _column_indices(layout: ParameterLayout, prefix: str) -> np.ndarray:
    """(6,) indices of one column in every leg's block."""
    return layout.per_leg * np.arange(N_LEGS) + layout.column(prefix)


def prior_mean_for(layout: ParameterLayout, options) -> np.ndarray:
    """(n_params,) prior means: zero, but the expansion coefficients' (the materials', or
    ``thermal_expansion_per_k``)."""
    mean = np.zeros(layout.n_params)
    if layout.thermal:
        mean[layout.term_indices("thermal")] = options.expansion_prior("legs")[0]
    if layout.plates:
        mean[_column_indices(layout, "tb")] = options.expansion_prior("base")[0]
        mean[_column_indices(layout, "tp")] = options.expansion_prior("platform")[0]
    return mean
