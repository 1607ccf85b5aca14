"""Authentication on a live server: bad cookies and unauthenticated bodies refused before anything is read,
private files, security headers, sign-out, and browser sessions that are each their own."""

from __future__ import annotations

import os
import stat
import threading
import time
from pathlib import Path

import httpx

from kinematics.geometry import PRESETS
from tests.app.live import login

PAPER = PRESETS["paper"]


def test_bad_cookies_are_401_or_a_login_redirect(live):
    for cookie in ("\xb2.abc", "9" * 5000 + ".ab", "1." + "a" * 64):
        header = [(b"cookie", f"subcal_session={cookie}".encode("latin-1"))]  # raw bytes, as a client may send
        with httpx.Client(base_url=live.url, headers=header) as c:
            assert c.get("/ui").status_code == 303
            assert c.get("/v1/actuators").status_code == 401


def _rss_mib(pid: int) -> float:
    line = next(x for x in Path(f"/proc/{pid}/status").read_text().splitlines() if x.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024


def test_unauthenticated_bodies_are_refused_before_they_are_read(live):
    pid = live.process.pid
    idle = _rss_mib(pid)
    peak = [idle]
    done = threading.Event()

    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], _rss_mib(pid))
            time.sleep(0.02)

    answers = []

    def post():
        body = b"[" + b"1.5," * (15 * 1024 * 1024) + b"1]"  # 60 MiB of JSON floats, no token
        try:
            answers.append(httpx.post(live.url + "/v1/actuators", content=body, timeout=60).status_code)
        except httpx.HTTPError:  # the server closed the connection before the body was sent: refused as well
            answers.append("closed")

    sampler = threading.Thread(target=sample)
    sampler.start()
    t0 = time.perf_counter()
    threads = [threading.Thread(target=post) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    done.set()
    sampler.join()
    assert set(answers) <= {401, "closed"} and 401 in answers, answers
    assert peak[0] - idle < 200, (idle, peak)  # was +1,493 MiB: every body buffered, then parsed
    assert elapsed < 10, elapsed
    r = httpx.post(live.url + "/v1/actuators", json={"name": "x", "geometry": "paper"})
    assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")
    assert httpx.get(live.url + "/v1/actuators", headers={"accept": "text/html"}).status_code == 303  # a browser


def test_private_files_security_headers_and_logout(live, tmp_path):
    data = live.data_dir
    assert stat.S_IMODE(os.stat(data).st_mode) == 0o700
    assert stat.S_IMODE(os.stat(data / "subcal.db").st_mode) & 0o077 == 0
    from app.core.security import load_or_create_token

    (tmp_path / "api_token").write_text("x" * 40)
    os.chmod(tmp_path / "api_token", 0o644)
    load_or_create_token(tmp_path, None)
    assert stat.S_IMODE(os.stat(tmp_path / "api_token").st_mode) == 0o600
    cookie = login(live)
    with httpx.Client(base_url=live.url, cookies={"subcal_session": cookie}) as c:
        page = c.get("/ui")
        assert page.status_code == 200
        for header in ("content-security-policy", "x-frame-options", "x-content-type-options"):
            assert header in page.headers
        c.post("/logout")
    with httpx.Client(base_url=live.url, cookies={"subcal_session": cookie}) as c:  # the old cookie is dead
        assert c.get("/ui").status_code == 303


def test_sign_out_remembers_only_cookies_it_signed_and_looks_them_up_at_once():
    from app.core import security

    token = "t" * 32
    forged = f"{'a' * 32}.{int(time.time()) + 3600}.{'0' * 64}"
    size = len(security._revoked)
    assert not security.revoke_session_cookie(forged, token) and len(security._revoked) == size
    assert not security.revoke_session_cookie(f"{int(time.time()) + 3600}.{'0' * 64}", token)  # the old shape
    for _ in range(20_000):  # a large sign-out list: lookups stay O(1)
        security._revoked[os.urandom(16).hex()] = int(time.time()) + 3600
    cookie = security.make_session_cookie(token)
    t0 = time.perf_counter()
    for _ in range(1000):
        assert security.session_cookie_valid(cookie, token)
    assert (time.perf_counter() - t0) / 1000 < 1e-3
    security._revoked.update({os.urandom(16).hex(): 1 for _ in range(10)})  # long expired
    security._next_prune[0] = 0.0
    assert security.revoke_session_cookie(cookie, token)
    assert not security.session_cookie_valid(cookie, token)
    assert all(expiry > time.time() for expiry in security._revoked.values())  # the expired ones were pruned


def test_each_sign_in_gets_its_own_random_session():
    from app.core import security

    token = "k" * 32
    now = time.time()
    first, second = security.make_session_cookie(token, now), security.make_session_cookie(token, now)
    assert first != second  # same second, different sessions (was the same cookie)
    security.revoke_session_cookie(first, token)
    assert not security.session_cookie_valid(first, token) and security.session_cookie_valid(second, token)
    third = security.make_session_cookie(token, now)
    assert security.session_cookie_valid(third, token)  # a sign-in after a sign-out is not the revoked cookie
