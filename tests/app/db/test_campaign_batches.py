"""A campaign's samples stored one batch per post (app/db/crud.py, app/services/campaigns.py): a post writes what
it adds and never reads the samples back as a document; the parsed batches equal one parse of every sample; a
campaign stored before the batches existed (migration 0008) reads and finishes as before."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from fastapi.testclient import TestClient

from app.api.deps import get_interactive, get_token, wake_dispatcher
from app.core.config import Settings
from app.db.session import MIGRATIONS, make_engine
from app.main import create_app
from app.services import campaigns
from kinematics.errors import InputError
from kinematics.geometry import PRESETS
from kinematics.session import Session
from tests.app.conftest import RecordingPool
from tests.app.live import paper_session_doc

PAPER = PRESETS["paper"].geometry
SAMPLES = paper_session_doc(2012, seed=21)
NOISE = SAMPLES["noise"]
SMALL_POST_BYTES = 20_000  # the document (plan, first design, history, answer, state) and four samples


def _client(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused-real-token"))
    app.dependency_overrides[get_token] = lambda: "t"
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    app.dependency_overrides[get_interactive] = RecordingPool
    return TestClient(app, headers={"Authorization": "Bearer t"})


def _written_bytes(client: TestClient, call) -> int:
    """Bytes of the SQL parameters the app sends while ``call()`` runs (what a post writes)."""
    engine = client.app.state.engine
    sizes: list[int] = []

    def record(_conn, _cursor, _statement, parameters, _context, _many):
        sizes.append(len(repr(parameters)))

    sa.event.listen(engine, "before_cursor_execute", record)
    try:
        assert call().status_code == 200
    finally:
        sa.event.remove(engine, "before_cursor_execute", record)
    return sum(sizes)


def test_a_campaign_post_writes_its_own_samples_and_not_the_ones_before(tmp_path):
    with _client(tmp_path) as c:
        actuator = c.post("/v1/actuators", json={"name": "batches", "geometry": "paper"}).json()["id"]
        body = {"target_position_mm": 1e-4, "max_poses": 5000, "noise": NOISE}
        campaign = c.post(f"/v1/actuators/{actuator}/campaigns", json=body).json()["id"]
        post = f"/v1/campaigns/{campaign}/measurements"
        written = []
        for k, n in ((0, 1000), (1004, 1000)):
            assert c.post(post, json={"samples": SAMPLES["samples"][k : k + n]}).status_code == 200
            small = SAMPLES["samples"][k + n : k + n + 4]
            written.append(_written_bytes(c, lambda small=small: c.post(post, json={"samples": small})))
        answer = c.get(f"/v1/campaigns/{campaign}").json()
        assert answer["n_samples"] == 2008
        # the old document rewrote ~280 bytes per stored sample: 280 kB at 1,004 samples, 560 kB at 2,008
        assert max(written) < SMALL_POST_BYTES, written
        assert abs(written[1] - written[0]) < SMALL_POST_BYTES / 2, written  # history and answer vary, not samples
        stored = c.app.state.sessionmaker()
        try:
            document = stored.execute(sa.text("SELECT document FROM campaigns")).scalar_one()
            batches = stored.execute(sa.text("SELECT n_samples FROM campaign_batches ORDER BY seq")).scalars().all()
        finally:
            stored.close()
        assert "samples" not in json.loads(document) and batches == [1000, 4, 1000, 4]
        finished = c.post(f"/v1/campaigns/{campaign}/finish")
        assert finished.status_code == 202
        session = c.get(f"/v1/sessions/{finished.json()['session_id']}").json()["document"]
        posted = [*SAMPLES["samples"][0:1004], *SAMPLES["samples"][1004:2008]]
        assert len(session["samples"]) == 2008
        np.testing.assert_allclose(
            [s["pose"] for s in session["samples"]], [s["pose"] for s in posted], rtol=0, atol=1e-12
        )


def _with_conditions(samples: list, start: float) -> list:
    return [{**s, "conditions": {"elevation_deg": start + k, "temperature_c": 10.0}} for k, s in enumerate(samples)]


@pytest.mark.parametrize("given", ["none", "per sample", "session"])
def test_campaign_batches_parse_to_what_one_parse_of_every_sample_gives(given):
    doc = {"noise": NOISE, "frame": "base"}
    parts = [SAMPLES["samples"][0:7], SAMPLES["samples"][7:9], SAMPLES["samples"][9:20]]
    if given == "per sample":
        parts = [_with_conditions(p, 20.0 + 10 * k) for k, p in enumerate(parts)]
    if given == "session":
        doc["conditions"] = {"elevation_deg": 45.0, "temperature_c": 3.0}
    stored = [campaigns.Measured.of(campaigns._session(doc, PAPER, parts[0])).to_bytes(), parts[1]]
    measured = campaigns.measured_of(doc, PAPER, [*stored, parts[2]])
    whole = Session.from_dict({**doc, "samples": [s for p in parts for s in p]}, default_geometry=PAPER)
    np.testing.assert_array_equal(measured.legs, whole.leg_lengths)
    np.testing.assert_array_equal(measured.poses, whole.poses)
    if whole.conditions is None:
        assert measured.conditions is None
    else:
        np.testing.assert_array_equal(measured.conditions, whole.conditions)


def test_a_batch_without_conditions_after_batches_with_them_names_the_first_sample_missing_them():
    doc = {"noise": NOISE, "frame": "base"}
    with_them = _with_conditions(SAMPLES["samples"][0:8], 30.0)
    with pytest.raises(InputError) as caught:
        campaigns.measured_of(doc, PAPER, [with_them, SAMPLES["samples"][8:10]])
    assert caught.value.field == "samples[8].conditions"
    with pytest.raises(InputError) as caught:
        campaigns.measured_of(doc, PAPER, [SAMPLES["samples"][8:10], with_them])
    assert caught.value.field == "samples[0].conditions"


def test_a_campaign_stored_before_batches_existed_reads_posts_and_finishes(tmp_path):
    """Migration 0008 moves a stored document's samples into a batch; the campaign goes on from there."""
    url = f"sqlite:///{tmp_path / 'subcal.db'}"
    engine = make_engine(url)
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0007")
    start = campaigns.start(PAPER, {"target_position_mm": 1e-4, "max_poses": 200, "noise": NOISE})
    old = {k: v for k, v in start.items() if k != "n_samples"}
    old["samples"] = SAMPLES["samples"][0:40]  # the format of 2026-12-24: every sample inside the document
    with engine.begin() as connection:
        connection.execute(
            sa.text("INSERT INTO actuators (id, name, geometry, created_at) VALUES (1, 'old', :g, '2026-12-24')"),
            {"g": json.dumps(PAPER.to_dict())},
        )
        connection.execute(
            sa.text(
                "INSERT INTO campaigns (id, actuator_id, status, document, version, created_at, updated_at) "
                "VALUES (1, 1, 'measuring', :d, 3, '2026-12-24', '2026-12-24')"
            ),
            {"d": json.dumps(old)},
        )
    engine.dispose()
    with _client(tmp_path) as c:
        assert c.get("/v1/campaigns/1").json()["n_samples"] == 40
        answer = c.post("/v1/campaigns/1/measurements", json={"samples": SAMPLES["samples"][40:44]})
        assert answer.status_code == 200 and answer.json()["n_samples"] == 44
        finished = c.post("/v1/campaigns/1/finish")
        assert finished.status_code == 202, finished.text
        session = c.get(f"/v1/sessions/{finished.json()['session_id']}").json()["document"]
        assert [s["leg_lengths"] for s in session["samples"]] == [s["leg_lengths"] for s in SAMPLES["samples"][:44]]
