"""Live campaigns: start, post measurements, read, list, finish into a session and a calibration job."""

from __future__ import annotations

import asyncio
from collections import defaultdict
from functools import partial

import anyio
from fastapi import APIRouter, HTTPException, Response
from starlette.concurrency import run_in_threadpool

from app.api.deps import ActuatorDep, InteractiveDep, SessionDep, SettingsDep, WakeDep
from app.api.routes.calibrations import _with_actuator_priors
from app.api.routes.sessions import duplicate_conflict
from app.api.schemas.campaigns import CampaignCreate, CampaignFinished, CampaignPublic, MeasurementsCreate
from app.api.schemas.documents import Id
from app.db import crud
from app.jobs.interactive import by_size
from app.jobs.queue import enqueue
from app.services import campaigns

router = APIRouter(tags=["campaigns"])

# one measurement of a campaign at a time in this process; the version check serialises across processes
_locks: defaultdict[int, asyncio.Lock] = defaultdict(asyncio.Lock)
TIMEOUT_S = 60.0  # an update takes ~0.1 s; the first design ~0.3 s
MAX_RETRIES = 5


def _campaign(db, campaign_id: int):
    campaign = crud.get_campaign(db, campaign_id)
    if campaign is None:
        raise HTTPException(404, f"campaign {campaign_id} not found")
    return campaign


@router.post("/actuators/{actuator_id}/campaigns", status_code=201, response_model=CampaignPublic)
async def start_campaign(
    actuator: ActuatorDep, body: CampaignCreate, db: SessionDep, response: Response, interactive: InteractiveDep
) -> CampaignPublic:
    """Start a live campaign; the answer carries the first ``next_poses`` (mm, deg): the smallest design that
    identifies the model with redundancy to spare, inside the declared stroke and workspace."""
    options = _with_actuator_priors(body.options, actuator)
    plan = body.model_dump(exclude={"options"}, exclude_none=True, mode="json")
    doc = await interactive.run(
        campaigns.start_document, actuator.geometry, plan, options, timeout_s=TIMEOUT_S, lane="quick"
    )
    campaign = crud.create_campaign(db, actuator.id, doc)
    response.headers["Location"] = f"/v1/campaigns/{campaign.id}"
    return CampaignPublic.of(campaign)


@router.get("/actuators/{actuator_id}/campaigns", response_model=list[CampaignPublic])
def list_campaigns(actuator: ActuatorDep, db: SessionDep) -> list[CampaignPublic]:
    """The actuator's campaigns, newest first (at most 100)."""
    return [CampaignPublic.of(c) for c in crud.list_campaigns(db, actuator.id)]


@router.get("/campaigns/{campaign_id}", response_model=CampaignPublic)
def read_campaign(campaign_id: Id, db: SessionDep) -> CampaignPublic:
    """A campaign with its last answer and the predicted accuracy against poses measured."""
    return CampaignPublic.of(_campaign(db, campaign_id))


@router.post("/campaigns/{campaign_id}/measurements", response_model=CampaignPublic)
async def post_measurements(
    campaign_id: Id, body: MeasurementsCreate, db: SessionDep, interactive: InteractiveDep
) -> CampaignPublic:
    """Add measured samples (mm, deg); the answer: the estimate's predicted accuracy and its basis, the learned
    noise, suspect samples with the pose to measure again, ``next_poses``, ``done`` and ``reason``. Bad samples
    are refused (422, naming ``samples[k]``) and nothing is stored."""
    samples = [s.model_dump(exclude_none=True, mode="json") for s in body.samples]
    async with _locks[campaign_id]:
        for _ in range(MAX_RETRIES):
            # the database on a worker thread (a locked SQLite file waits there, not on the event loop); the stored
            # samples arrive parsed (bytes), never as the document they used to be re-read in
            campaign, parts = await run_in_threadpool(_campaign_and_parts, db, campaign_id)
            if campaign.status == "finished":
                raise _finished_conflict(campaign)
            doc, posted = await interactive.run(
                campaigns.add_document,
                campaign.document,
                campaign.actuator.geometry,
                parts,
                samples,
                timeout_s=TIMEOUT_S,
                lane="quick",
            )
            status = "done" if doc["answer"]["done"] else "measuring"
            try:
                saved = await run_in_threadpool(
                    crud.save_campaign, db, campaign, campaign.version, (samples, posted), document=doc, status=status
                )
            except crud.CampaignConflict:
                continue  # another process stored first: compute again on its samples
            return CampaignPublic.of(saved)
    raise HTTPException(409, f"campaign {campaign_id} is being written by other requests: post again")


def _campaign_and_parts(db, campaign_id: int):
    campaign = _campaign(db, campaign_id)
    campaign.actuator  # loaded here, on the worker thread  # noqa: B018
    return campaign, crud.campaign_parts(db, campaign_id)


def _finished_conflict(campaign) -> HTTPException:
    """409 for a campaign finished already, naming what its finish stored."""
    return HTTPException(
        409,
        f"campaign {campaign.id} is finished already: session {campaign.session_id}, "
        f"calibration /v1/calibrations/{campaign.calibration_id}",
    )


@router.post("/campaigns/{campaign_id}/finish", status_code=202, response_model=CampaignFinished)
def finish_campaign(
    campaign_id: Id,
    db: SessionDep,
    settings: SettingsDep,
    wake: WakeDep,
    response: Response,
    interactive: InteractiveDep,
) -> CampaignFinished:
    """Store the measurements as a session and queue its calibration (the batch pipeline, exactly as
    ``POST /v1/sessions/{id}/calibrations`` with the campaign's options).

    One transaction: the campaign is marked finished (guarded by its version), the session stored and the
    job queued, committed together. A second finish, on this process or another, answers 409 naming the
    calibration; a full queue answers 503 and stores nothing; too few samples for a calibration: 422.
    A plain ``def``: the transaction may wait for another process's lock, on a worker thread, never on
    the event loop."""
    campaign = _campaign(db, campaign_id)
    if campaign.status == "finished":
        raise _finished_conflict(campaign)
    options = campaigns.with_target(
        _with_actuator_priors(campaigns.options_of(campaign.document), campaign.actuator), campaign.document
    )
    args = (campaign.document, campaign.actuator.geometry, crud.campaign_parts(db, campaign_id), options, campaign.id)
    size = campaigns.document_bytes(campaign.document)
    prepared = anyio.from_thread.run(partial(by_size, interactive, size, campaigns.finished_session, *args))
    try:
        crud.claim_campaign_finish(db, campaign, campaign.version)
    except crud.CampaignConflict:
        raise _finished_conflict(_campaign(db, campaign_id)) from None
    try:
        stored = crud.create_session(
            db,
            campaign.actuator_id,
            "application/json",
            str(prepared.text),
            prepared.text,
            prepared.n_samples,
            prepared.summary,
            commit=False,
            digest=prepared.digest,
        )
    except crud.DuplicateSession as exc:  # the campaign's samples were uploaded as a session already
        raise duplicate_conflict(exc) from None
    job = enqueue(db, stored.id, campaign.actuator_id, options, settings.queue_limit, commit=False)
    campaign.session_id, campaign.calibration_id = stored.id, job.id
    db.commit()
    wake()
    url = f"/v1/calibrations/{job.id}"
    response.headers["Location"] = url
    return CampaignFinished(id=job.id, status=job.status, url=url, session_id=stored.id)
