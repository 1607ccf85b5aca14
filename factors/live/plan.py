"""What a live campaign aims at: its targets and limits, the one definition (docs/live-campaign.md).

A pydantic model, like the calibration options: the library, the CLI and the REST body
(``app.api.schemas.campaigns.CampaignCreate`` extends it) validate with the same bounds and defaults.
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from factors.options import StrictModel

NO_TARGET = "a campaign needs a target: target_position_mm (mm) or target_orientation_deg (deg)"


class CampaignPlan(StrictModel):
    """What a campaign aims at; at least one target is set. Construct from user input with
    :meth:`~factors.options.StrictModel.from_dict` (InputError naming the field).

    Attributes:
        target_position_mm: the predicted mean position command error to reach (mm), or None.
        target_orientation_deg: the same for orientation (deg), or None.
        max_poses: measured samples at most (re-measurements count).
        batch: poses suggested per step.
    """

    field_prefix: ClassVar[str] = ""

    target_position_mm: float | None = Field(None, gt=0, le=1e3, description="predicted mean position error, mm")
    target_orientation_deg: float | None = Field(None, gt=0, le=90, description="predicted mean angle error, deg")
    max_poses: int = Field(200, ge=1, le=100_000, description="samples at most (re-measurements count)")
    batch: int = Field(4, ge=1, le=50, description="poses suggested per step")

    @model_validator(mode="after")
    def _a_target(self) -> CampaignPlan:
        if self.target_position_mm is None and self.target_orientation_deg is None:
            error = InitErrorDetails(
                type=PydanticCustomError("missing_target", NO_TARGET), loc=("target_position_mm",), input=None
            )
            raise ValidationError.from_exception_data(type(self).__name__, [error])
        return self

    def targets(self) -> tuple[float | None, float | None]:
        """(position mm, orientation deg), each None when not set."""
        return self.target_position_mm, self.target_orientation_deg
