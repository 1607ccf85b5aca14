"""Issue 31 item 8's probes for ``subcal bench production``: cost that grows with what was stored.

1. ``big_body``: the API process's peak resident memory (``VmHWM``) before and after one authenticated 60 MiB
   JSON session body that the sample limit refuses (its answer and status);
2. ``campaign_growth``: a campaign grown to 8,000 samples in posts of 1,000; after each, a post of 4 samples
   (its seconds at 1,000 and at 8,000 samples), and ``/health``'s slowest answer meanwhile;
3. ``health_while_big``: ``/health`` polled every 20 ms while a 100,000-sample session is uploaded, read back,
   its calibration started, and while the 8,000-sample campaign is finished: the slowest answer of each phase.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import httpx

from benchmarks.local_server import Server

BIG_BODY_MIB = 60
GROWN, STEP, SMALL = 8000, 1000, 4
BIG_SESSION = 100_000


def _peak_rss_mib(pid: int) -> float:
    """Peak resident set of process ``pid`` (MiB), from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class HealthWatch:
    """Polls ``/health`` from a thread every 20 ms; ``slowest()`` since the last ``reset()`` (s)."""

    def __init__(self, url: str):
        self.url, self.times, self.failed, self._stop = url + "/health", [], 0, threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        with httpx.Client(timeout=60) as c:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                try:
                    self.failed += c.get(self.url).status_code != 200
                except httpx.HTTPError:
                    self.failed += 1
                self.times.append(time.perf_counter() - t0)
                time.sleep(0.02)

    def __enter__(self) -> HealthWatch:
        self._thread.start()
        return self

    def __exit__(self, *_exc) -> None:
        self._stop.set()
        self._thread.join()

    def reset(self) -> None:
        time.sleep(0.1)  # the poll that straddles the phase boundary counts for the phase
        self.times = []

    def slowest(self) -> float:
        time.sleep(0.1)
        return round(max(self.times, default=float("nan")), 3)


def _session_doc(n: int, seed: int) -> dict:
    from kinematics.geometry import PRESETS
    from kinematics.simulate import noise_for_level, simulate_campaign

    paper = PRESETS["paper"]
    return simulate_campaign(
        paper.geometry, paper.workspace, noise_for_level("mid"), n_samples=n, seed=seed
    ).session.to_dict()


def big_body(server: Server, c: httpx.Client, actuator: int) -> dict:
    """One 60 MiB JSON body of samples (beyond the sample limit): answer, seconds, peak memory before/after."""
    sample = '{"leg_lengths":[1,1,1,1,1,1],"pose":[0,0,0,0,0,0]},'
    count = BIG_BODY_MIB * 1024 * 1024 // len(sample)
    body = ('{"noise":{"position_mm":0.01,"orientation_deg":0.001},"samples":[' + sample * count)[:-1] + "]}"
    before = _peak_rss_mib(server.process.pid)
    t0 = time.perf_counter()
    r = c.post(
        f"/v1/actuators/{actuator}/sessions", content=body.encode(), headers={"content-type": "application/json"}
    )
    return {
        "status": r.status_code,
        "seconds": round(time.perf_counter() - t0, 2),
        "peak_rss_mib_before": round(before),
        "peak_rss_mib_after": round(_peak_rss_mib(server.process.pid)),
    }


def campaign_growth(c: httpx.Client, actuator: int, watch: HealthWatch) -> tuple[dict, int]:
    """A campaign grown to 8,000 samples: the seconds of a 4-sample post at each size; (figures, campaign id)."""
    doc = _session_doc(GROWN + SMALL * GROWN // STEP, seed=3)
    body = {"target_position_mm": 1e-4, "max_poses": 2 * GROWN, "noise": doc["noise"]}
    campaign = c.post(f"/v1/actuators/{actuator}/campaigns", json=body).json()["id"]
    small, extra = {}, GROWN
    watch.reset()
    for k in range(0, GROWN, STEP):
        c.post(f"/v1/campaigns/{campaign}/measurements", json={"samples": doc["samples"][k : k + STEP]})
        t0 = time.perf_counter()
        r = c.post(f"/v1/campaigns/{campaign}/measurements", json={"samples": doc["samples"][extra : extra + SMALL]})
        small[k + STEP] = (r.status_code, round(time.perf_counter() - t0, 3))
        extra += SMALL
    return {"small_post_seconds": small, "health_max_s": watch.slowest()}, campaign


def health_while_big(c: httpx.Client, actuator: int, campaign: int, watch: HealthWatch) -> dict:
    """/health's slowest answer during each big-document phase, and each phase's status and seconds."""
    text = json.dumps(_session_doc(BIG_SESSION, seed=4))
    phases: dict = {}

    def phase(name, call):
        watch.reset()
        t0 = time.perf_counter()
        r = call()
        phases[name] = {"status": r.status_code, "seconds": round(time.perf_counter() - t0, 2)}
        phases[name]["health_max_s"] = watch.slowest()
        return r

    headers = {"content-type": "application/json"}
    session = phase("upload", lambda: c.post(f"/v1/actuators/{actuator}/sessions", content=text, headers=headers))
    sid = session.json()["id"]
    phase("read", lambda: c.get(f"/v1/sessions/{sid}"))
    phase("calibrate", lambda: c.post(f"/v1/sessions/{sid}/calibrations", json={}))
    phase("finish_campaign", lambda: c.post(f"/v1/campaigns/{campaign}/finish"))
    return phases


def run_probes(server: Server) -> dict:
    """The three probes on one running server (bigger limits than the defaults where a probe needs them)."""
    with server.client() as c, HealthWatch(server.url) as watch:
        c.timeout = 600
        actuator = c.post("/v1/actuators", json={"name": "big", "geometry": "paper"}).json()["id"]
        out = {"big_body": big_body(server, c, actuator)}
        out["campaign_growth"], campaign = campaign_growth(c, actuator, watch)
        out["health_while_big"] = health_while_big(c, actuator, campaign, watch)
        out["health_failed"] = watch.failed
    return out


def markdown(r: dict) -> list[str]:
    """The probes' figures as Markdown list lines."""
    b, g, h = r["big_body"], r["campaign_growth"], r["health_while_big"]
    posts = ", ".join(f"{n}: {s} s" for n, (_, s) in g["small_post_seconds"].items())
    phases = ", ".join(f"{k} {v['status']} in {v['seconds']} s (/health {v['health_max_s']} s)" for k, v in h.items())
    return [
        f"- a {BIG_BODY_MIB} MiB body beyond the sample limit: {b['status']} in {b['seconds']} s, API peak memory "
        f"{b['peak_rss_mib_before']} -> {b['peak_rss_mib_after']} MiB",
        f"- a {SMALL}-sample campaign post after n samples: {posts}; /health slowest {g['health_max_s']} s",
        f"- {BIG_SESSION:,}-sample session and the {GROWN:,}-sample campaign: {phases}; /health failures "
        f"{r['health_failed']}",
    ]
