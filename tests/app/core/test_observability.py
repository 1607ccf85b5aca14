"""What the service tells its operator: one metrics label for junk methods, its URL in the log, no traceback."""

from __future__ import annotations

import httpx

from kinematics.geometry import PRESETS

PAPER = PRESETS["paper"]


def test_unknown_methods_share_one_metrics_label(live):
    with httpx.Client(base_url=live.url) as c:
        for method in ("FOO", "BAR", "BAZ"):
            c.request(method, "/v1/actuators")
        text = c.get("/metrics").text
    assert 'method="FOO"' not in text and 'method="other"' in text


def test_server_logs_its_url(live):
    live.log.flush()
    lines = (live.data_dir / f"server-{live.port}.log").read_text().splitlines()
    url = f"http://127.0.0.1:{live.port}"
    starting = next(k for k, line in enumerate(lines) if f"starting on {url}" in line)
    ready = next(k for k, line in enumerate(lines) if f"ready on {url}" in line)
    assert starting == 0 and ready > starting  # "starting" first; "ready" once the port accepts (was "listening"
    # ~21 s before it did)
