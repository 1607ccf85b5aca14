"""Request and response schemas of live campaigns (docs/live-campaign.md). Units: mm and deg.

The bodies are checked for shape here; :mod:`app.services.campaigns` then checks what needs the
actuator (stroke, workspace) with the messages the CLI gives too.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from app.api.schemas.documents import ConditionsDoc, NoiseDoc, SampleDoc, Strict, UtcDatetime
from factors.live.plan import CampaignPlan
from factors.options import CalibrationOptions

Pose6 = list[float]


class CampaignCreate(CampaignPlan):
    """Body of ``POST /v1/actuators/{id}/campaigns``: the plan (:class:`factors.live.plan.CampaignPlan`, its one
    definition: targets, ``max_poses``, ``batch``) and what the campaign measures with."""

    frame: Literal["base", "tracker"] = "base"
    noise: NoiseDoc
    conditions: ConditionsDoc | None = Field(None, description="the campaign's elevation and temperature")
    options: CalibrationOptions | None = Field(None, description="default: the actuator's priors")


class MeasurementsCreate(Strict):
    """Body of ``POST /v1/campaigns/{id}/measurements``: one or more samples, as in a Session."""

    samples: list[SampleDoc] = Field(min_length=1, max_length=1000)


class CampaignOutlier(BaseModel):
    """A sample of this measurement whose reading the others do not predict."""

    index: int
    statistic: float = Field(description="deletion statistic, chi-square with 6 dof on clean data")
    pose: Pose6 = Field(description="the pose to measure again [x, y, z, roll, pitch, yaw], mm and deg")
    left_out: bool = Field(description="beyond the outlier threshold: not in the estimate")
    suggestion: str


class LearnedNoise(BaseModel):
    """A noise the data gave (mm, deg): a measurement, not a declaration, so without the declared noise's bounds
    (:class:`kinematics.noise.NoiseDoc`; a learned sigma may lie below them)."""

    position_mm: float
    orientation_deg: float
    leg_length_mm: float = 0.0
    instrument_trusted: bool = False


class CampaignAnswer(BaseModel):
    """The answer after a measurement (or at creation)."""

    n_samples: int
    predicted_position_mm: float | None = Field(description="mean command error over the workspace, mm")
    predicted_orientation_deg: float | None = Field(description="deg")
    basis: str
    noise: LearnedNoise | None = Field(description="the learned noise")
    noise_learned: bool
    converged: bool | None
    outliers: list[CampaignOutlier]
    next_poses: list[Pose6] = Field(description="inside the declared stroke and workspace, mm and deg")
    done: bool
    reason: str
    poses_needed: int | None = Field(description="samples the target needs at the learned noise (extrapolated)")


class CampaignPoint(BaseModel):
    """One point of the predicted accuracy against poses measured."""

    n_samples: int
    predicted_position_mm: float | None
    predicted_orientation_deg: float | None
    done: bool


class CampaignPublic(BaseModel):
    """A stored campaign."""

    id: int
    actuator_id: int
    status: Literal["measuring", "done", "finished"]
    target_position_mm: float | None
    target_orientation_deg: float | None
    max_poses: int
    batch: int
    frame: str
    n_samples: int
    next_poses: list[Pose6] = Field(description="the answer's: poses to measure next, mm and deg")
    done: bool = Field(description="the answer's: whether to stop")
    reason: str = Field(description="the answer's: why (or why not yet)")
    answer: CampaignAnswer
    history: list[CampaignPoint]
    session_id: int | None
    calibration_id: int | None
    created_at: UtcDatetime
    updated_at: UtcDatetime

    @classmethod
    def of(cls, campaign) -> CampaignPublic:
        """The public form of a stored :class:`app.db.models.Campaign`."""
        doc = campaign.document
        return cls(
            id=campaign.id,
            actuator_id=campaign.actuator_id,
            status=campaign.status,
            **doc["plan"],
            frame=doc["frame"],
            n_samples=doc["n_samples"],
            next_poses=doc["answer"]["next_poses"],
            done=doc["answer"]["done"],
            reason=doc["answer"]["reason"],
            answer=doc["answer"],
            history=doc["history"],
            session_id=campaign.session_id,
            calibration_id=campaign.calibration_id,
            created_at=campaign.created_at,
            updated_at=campaign.updated_at,
        )


class CampaignFinished(BaseModel):
    """Answer of ``POST /v1/campaigns/{id}/finish`` (202): the stored session and its calibration job."""

    id: int = Field(description="the calibration's id")
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    url: str
    session_id: int
