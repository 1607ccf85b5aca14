"""Condition terms in the calibration: checks before the solve, and the test of each term after it.

Before: a term the conditions present cannot identify is refused
(:func:`check_terms`): gravity needs three distinct elevations (its two
coefficients and the length offset span {1, cos el, sin el}), the thermal term
two distinct temperatures, and both together need temperature not to be a
function of elevation. Nearly collinear conditions are warned about.

After: for each term a likelihood-ratio test (:func:`term_tests`). The model
without the term is refitted by Gauss-Newton from the solution, with the same
component weights and noise, and ``LR = chi2_without - chi2_with`` (data only,
whitened) is compared with chi-square of the term's parameter count; AIC and
BIC differences are reported beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
from scipy.special import chdtrc  # chi2.sf without importing scipy.stats (~1.5 s)

from factors.problem.core import CalibrationProblem, State
from factors.result.reader import ReadsBlock
from factors.result.schema import ConditionsPublic, LegTermsPublic, TermTestPublic, number
from factors.solve.gauss_newton import Loss, solve
from factors.terms.smoothness import StrokeSmoothness
from factors.thresholds import (
    COLLINEAR_R2,
    LSTSQ_RCOND,
    MIN_APPROACHES_PER_SIDE,
    MIN_ELEVATION_SPAN_DEG,
    ROUNDING,
)
from kinematics.backlash import DEFAULT_APPROACH, approach_signs
from kinematics.campaign import session_slices
from kinematics.condition_plan import temperature_explained_by_elevation
from kinematics.conditions import TERMS, conditions_to_dict, parse_conditions, range_from_dict, range_to_dict
from kinematics.errors import InputError
from kinematics.session import Session


def reference_conditions(session: Session, options) -> np.ndarray | None:
    """(2,) where the terms vanish: ``options.reference_conditions``, else the data's mean; None without conditions."""
    if options.reference_conditions is not None:
        r = options.reference_conditions
        return np.array([r.elevation_deg, r.temperature_c])
    return None if session.conditions is None else session.conditions.mean(axis=0)


def _distinct(values: np.ndarray) -> np.ndarray:
    return np.unique(np.round(values, 6))


def elevation_explains_temperature(conditions: np.ndarray) -> float:
    """R^2 of temperature regressed on [1, cos el, sin el] over the samples' (N, 2) conditions (1: fully
    confounded)."""
    return temperature_explained_by_elevation(conditions[:, 0], conditions[:, 1])


def check_terms(session: Session, terms: tuple[str, ...]) -> list[str]:
    """Refuse terms (of :data:`kinematics.conditions.MODEL_TERMS`) the data cannot identify; warnings for weak or
    confounded ones. Raises InputError on ``options.terms``, saying which conditions (or approach directions)
    are missing."""
    if "backlash" in terms:
        _check_approaches(session)
    terms = tuple(t for t in terms if t in TERMS)
    if not terms:
        return []
    if session.conditions is None:
        raise InputError(
            "options.terms",
            f"{list(terms)} need conditions: give each session (or sample) its "
            '"conditions": {"elevation_deg", "temperature_c"}',
        )
    el, T = session.conditions[:, 0], session.conditions[:, 1]
    warnings = []
    if "gravity" in terms:
        levels = _distinct(el)
        if levels.size < 3:
            raise InputError(
                "options.terms",
                f"'gravity' needs samples at three or more distinct elevations; these have {levels.size} "
                f"({', '.join(f'{v:g}' for v in levels)} deg): with fewer, a_i and b_i cannot be told from the "
                "length offsets. Add a session at another elevation or drop the term",
            )
        if np.ptp(el) < MIN_ELEVATION_SPAN_DEG:
            warnings.append(f"elevations span only {np.ptp(el):.1f} deg: the gravity terms are weakly determined")
    if "thermal" in terms and _distinct(T).size < 2:
        raise InputError(
            "options.terms",
            f"'thermal' needs samples at two or more distinct temperatures; all are at {T[0]:g} C. "
            "Add a session at another temperature or drop the term",
        )
    if "gravity" in terms and "thermal" in terms:
        r2 = elevation_explains_temperature(session.conditions)
        if r2 > 1 - ROUNDING:
            raise InputError(
                "options.terms",
                "gravity and thermal together: temperature is a function of elevation in these sessions "
                "(each elevation at one temperature, three elevations or fewer), so the two terms cannot "
                "be separated. Add a session at a new elevation and temperature, or estimate one term",
            )
        if r2 > COLLINEAR_R2:
            warnings.append(
                f"elevation explains {100 * r2:.0f} % of the temperature variation across the samples: the "
                "gravity and thermal terms are confounded (large, correlated uncertainties); measure at "
                "uncorrelated elevations and temperatures"
            )
    elif _distinct(el).size >= 3 and _distinct(T).size >= 2:
        r2 = elevation_explains_temperature(session.conditions)
        if r2 > COLLINEAR_R2:
            other = "gravity" if "thermal" in terms else "thermal"
            warnings.append(
                f"elevation explains {100 * r2:.0f} % of the temperature variation across the samples: an "
                f"unmodelled {other} effect would be taken for the {terms[0]} term; ask for both terms"
            )
    return warnings


def _check_approaches(session: Session) -> None:
    """Refuse the backlash term when a leg was not approached from each side ``MIN_APPROACHES_PER_SIDE`` times
    (its ``k_i`` would be its length offset's twin)."""
    d = approach_signs(session.leg_lengths, session_slices(session))
    fewest = np.minimum((d > 0).sum(axis=0), (d < 0).sum(axis=0))
    if fewest.min() < MIN_APPROACHES_PER_SIDE:
        leg = int(np.argmin(fewest))
        raise InputError(
            "options.terms",
            f"'backlash' needs each leg approached from below and from above at least {MIN_APPROACHES_PER_SIDE} "
            f"times in the samples' order; leg {leg + 1} has {int((d[:, leg] > 0).sum())} up and "
            f"{int((d[:, leg] < 0).sum())} down moves. Measure in a random order or with subcal design "
            "--approach both-sides, or drop the term",
        )


@dataclass(frozen=True, kw_only=True)
class TermTest:
    """The likelihood-ratio test of one condition term (module docstring).

    Attributes:
        term: ``"gravity"`` or ``"thermal"``.
        n_parameters: its parameter count (degrees of freedom of the test).
        lr_statistic: ``chi2_without - chi2_with`` (whitened, data only).
        p_value: chi-square survival probability of the statistic.
        delta_aic, delta_bic: information-criterion gain of keeping the term (positive: keep it).
        supported: p-value below the options' ``term_test_level``.
    """

    term: str
    n_parameters: int
    lr_statistic: float
    p_value: float
    delta_aic: float
    delta_bic: float
    supported: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return dict(self.__dict__)

    @classmethod
    def from_block(cls, block: TermTestPublic) -> TermTest:
        """The test of a validated block (:class:`factors.result.schema.TermTestPublic`; null numbers read as NaN)."""
        numbers = {k: number(getattr(block, k)) for k in ("lr_statistic", "p_value", "delta_aic", "delta_bic")}
        return cls(term=block.term, n_parameters=block.n_parameters, supported=block.supported, **numbers)


def _data_chi2(problem: CalibrationProblem, state: State, weights: np.ndarray) -> float:
    e = problem.whitened(state)
    return float(np.sum(weights * e**2))


NEGATIVE_LR_ROUNDING = 1e-6  # chi-square units: a negative statistic smaller than this is rounding


def _refit_without(problem: CalibrationProblem, state: State, weights: np.ndarray, fixed: np.ndarray):
    """Gauss-Newton from ``state`` with the parameters ``fixed`` held at zero (same weights, noise, priors)."""
    theta = state.theta.copy()
    theta[fixed] = 0.0
    free = np.ones(problem.n_unknowns, bool)
    free[fixed] = False
    # least squares: a weakly identified remainder must not stop the test
    return solve(
        problem,
        State(theta, state.poses),
        Loss("fixed", weights=weights),
        free=free,
        max_linearizations=20,
        rcond=LSTSQ_RCOND,
    )


def term_tests(
    problem: CalibrationProblem, state: State, weights: np.ndarray, level: float, terms: Sequence[str] | None = None
) -> tuple[list[TermTest], list[str]]:
    """One :class:`TermTest` per term of the problem's layout (condition terms, then leg terms; or ``terms``, e.g.
    with ``"scale"``, the scale errors' block) at the solution ``state``, and warnings (a refit that did not
    converge, a likelihood ratio that came out negative and was taken as 0)."""
    full = _data_chi2(problem, state, weights)
    n_kept = int((weights > 0).sum())
    tests, warnings = [], []
    for term in problem.layout.model_terms if terms is None else terms:
        fixed = problem.layout.term_indices(term)
        refit = _refit_without(problem, state, weights, fixed)
        if not refit.termination.converged:
            warnings.append(f"the refit without the {term} term did not converge: {refit.termination.message}")
        reduced = _data_chi2(problem, refit.state, weights)
        k = problem.term_dof(term)  # a shared column counts once, a tied one not at all
        lr = reduced - full
        if lr < -NEGATIVE_LR_ROUNDING:
            warnings.append(
                f"the likelihood ratio of the {term} term came out negative ({lr:.3g}): the fit without it is no "
                "worse, so the statistic is taken as 0 (not supported)"
            )
        lr = max(lr, 0.0)  # within rounding of zero: no term
        p = float(chdtrc(k, lr))
        tests.append(
            TermTest(
                term=term,
                n_parameters=k,
                lr_statistic=lr,
                p_value=p,
                delta_aic=lr - 2 * k,
                delta_bic=lr - k * np.log(n_kept),
                supported=p < level,
            )
        )
    return tests, warnings


def _term_fields(block: ConditionsPublic | LegTermsPublic) -> dict[str, tuple]:
    """The fields a validated ``conditions`` or ``leg_terms`` block shares: terms, tests, requested (absent in
    documents of earlier versions: the terms) and dropped."""
    requested = block.terms if block.requested is None else block.requested
    tests = tuple(TermTest.from_block(t) for t in block.tests)
    return {"terms": tuple(block.terms), "tests": tests, "requested": tuple(requested), "dropped": tuple(block.dropped)}


@dataclass(frozen=True, kw_only=True)
class ConditionsFit(ReadsBlock):
    """The ``conditions`` block of a result with condition terms.

    Attributes:
        terms: the terms estimated.
        reference: (2,) reference conditions [elevation deg, temperature C].
        data_range: (2, 2) [[el min, el max], [T min, T max]] of the samples.
        tests: one test per requested term.
        requested: the terms the options asked for.
        dropped: requested terms the tests did not support, left out of the model.
    """

    schema: ClassVar[type] = ConditionsPublic  # the block's one definition
    where: ClassVar[str] = "conditions"

    terms: tuple[str, ...]
    reference: np.ndarray
    data_range: np.ndarray
    tests: tuple[TermTest, ...] = ()
    requested: tuple[str, ...] = ()
    dropped: tuple[str, ...] = ()

    @classmethod
    def of(
        cls, session: Session, reference: np.ndarray, tests: list[TermTest], requested: tuple[str, ...]
    ) -> ConditionsFit:
        """The block of a solved ``session`` (combined or single)."""
        c = session.conditions
        data_range = np.stack([c.min(axis=0), c.max(axis=0)], axis=1)
        return cls(
            terms=tuple(t.term for t in tests),
            reference=reference,
            data_range=data_range,
            tests=tuple(tests),
            requested=requested,
        )

    def test(self, term: str) -> TermTest | None:
        """The test of ``term``, or None."""
        return next((t for t in self.tests if t.term == term), None)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (deg, C)."""
        return {
            "terms": list(self.terms),
            "requested": list(self.requested),
            "dropped": list(self.dropped),
            "reference": conditions_to_dict(self.reference),
            "range": range_to_dict(self.data_range),
            "tests": [t.to_dict() for t in self.tests],
        }

    @classmethod
    def from_block(cls, block: ConditionsPublic, where: str) -> ConditionsFit:
        """The block of a validated ``conditions`` block (:class:`ConditionsPublic`)."""
        try:
            data_range = range_from_dict(block.range.model_dump())
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}.range", "expected [min, max] per condition (deg, C)") from None
        return cls(
            **_term_fields(block),
            reference=parse_conditions(block.reference, f"{where}.reference"),
            data_range=data_range,
        )


@dataclass(frozen=True, kw_only=True)
class LegTermsFit(ReadsBlock):
    """The ``leg_terms`` block of a result with leg terms (:data:`kinematics.parameters.LEG_TERMS`).

    Attributes:
        terms: the leg terms estimated; tests: one test per requested leg term.
        approach: how the calibration took each sample's approach directions (:mod:`kinematics.backlash`:
            ``sequence``, the samples of each session in the order commanded); commands default to it.
        requested: the leg terms the options asked for; dropped: those the tests did not support.
        pitch_lead_mm: the pitch term's lead (mm), or None; stroke_range_mm: ((min, max) mm per leg) the stroke
            term's range (:mod:`kinematics.leg_terms`), or None; stroke_smoothness: its spline part's prior, or None.
    """

    schema: ClassVar[type] = LegTermsPublic  # the block's one definition
    where: ClassVar[str] = "leg_terms"

    terms: tuple[str, ...]
    tests: tuple[TermTest, ...] = ()
    approach: str = DEFAULT_APPROACH
    requested: tuple[str, ...] = ()
    dropped: tuple[str, ...] = ()
    pitch_lead_mm: float | None = None
    stroke_range_mm: tuple[tuple[float, float], ...] | None = None
    stroke_smoothness: StrokeSmoothness | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "terms": list(self.terms),
            "requested": list(self.requested),
            "dropped": list(self.dropped),
            "approach": self.approach,
            "tests": [t.to_dict() for t in self.tests],
            **({} if self.pitch_lead_mm is None else {"pitch_lead_mm": self.pitch_lead_mm}),
            **({} if self.stroke_range_mm is None else {"stroke_range_mm": [list(r) for r in self.stroke_range_mm]}),
            **({} if self.stroke_smoothness is None else {"stroke_smoothness": self.stroke_smoothness.to_dict()}),
        }

    @classmethod
    def from_block(cls, block: LegTermsPublic, where: str) -> LegTermsFit:
        """The block of a validated ``leg_terms`` block (:class:`LegTermsPublic`)."""
        stroke, smooth = block.stroke_range_mm, block.stroke_smoothness
        return cls(
            **_term_fields(block),
            approach=block.approach,
            pitch_lead_mm=block.pitch_lead_mm,
            stroke_range_mm=None if stroke is None else tuple(stroke),
            stroke_smoothness=None if smooth is None else StrokeSmoothness.from_block(smooth),
        )

    def layout_of(self, layout):
        """``layout`` (read from parameter names) with this block's pitch lead and stroke range.

        Raises:
            InputError: when its leg terms need a constant this block lacks.
        """
        if layout.pitch and self.pitch_lead_mm is None:
            raise InputError("leg_terms.pitch_lead_mm", "the pitch term's lead is missing (mm)")
        if layout.stroke and self.stroke_range_mm is None:
            raise InputError("leg_terms.stroke_range_mm", "the stroke term's range is missing ([min, max] mm per leg)")
        lead, stroke = self.pitch_lead_mm if layout.pitch else None, self.stroke_range_mm if layout.stroke else None
        return replace(layout, pitch_lead_mm=lead, stroke_mm=stroke)
