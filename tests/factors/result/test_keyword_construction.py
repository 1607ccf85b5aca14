"""The Result's parts (factors.result and the blocks it carries) are built by keyword only: a positional
construction of eleven fields cannot say which figure went where."""

from __future__ import annotations

import dataclasses

import pytest

from factors.accuracy.block import Accuracy
from factors.accuracy.cross_validation import CrossValidation
from factors.accuracy.held_out import HeldOutEvidence
from factors.accuracy.structure_tests import StructureTest
from factors.drift.commands import CommandTest
from factors.drift.compare import Drift
from factors.result.document import CalibrationResult
from factors.result.registration import Registration, Reregistration
from factors.result.validation import ErrorSummary, MeasuredErrors, Validation
from factors.solve.gauss_newton import Termination
from factors.solve.noise import NoiseEstimate
from factors.solve.quality import Quality
from factors.terms.fit import ConditionsFit, TermTest

PARTS = (
    CalibrationResult,
    Accuracy,
    CrossValidation,
    HeldOutEvidence,
    StructureTest,
    Registration,
    Reregistration,
    ErrorSummary,
    MeasuredErrors,
    Validation,
    Termination,
    NoiseEstimate,
    Quality,
    TermTest,
    ConditionsFit,
    Drift,
    CommandTest,
)


@pytest.mark.parametrize("part", PARTS, ids=lambda c: c.__name__)
def test_every_field_of_the_results_parts_is_keyword_only(part):
    positional = [f.name for f in dataclasses.fields(part) if f.init and not f.kw_only]
    assert not positional, f"{part.__name__}: {positional}"


def test_a_positional_construction_is_refused():
    with pytest.raises(TypeError):
        Termination(0, "converged")  # type: ignore[misc]
