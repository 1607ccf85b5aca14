"""The CLI starts in milliseconds: ``subcal --help`` imports nothing of the estimator or the service, and a
calibration imports neither ``scipy.stats`` (~1.5 s) nor the service (FastAPI, SQLAlchemy, uvicorn) nor
matplotlib. On the main of 2026-12-18 ``subcal --help`` imported all of them (1.4 s)."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY_FOR_HELP = ("numpy", "scipy", "gtsam", "pydantic", "fastapi", "sqlalchemy", "matplotlib", "factors", "httpx")
HEAVY_FOR_CALIBRATE = ("scipy.stats", "fastapi", "sqlalchemy", "uvicorn", "matplotlib", "jinja2", "httpx")


def _modules_after(code: str) -> set[str]:
    script = f"import sys, json\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def _loaded(modules: set[str], heavy: tuple[str, ...]) -> list[str]:
    return sorted(h for h in heavy if any(m == h or m.startswith(h + ".") for m in modules))


def test_help_imports_nothing_heavy():
    code = (
        "from app.cli.main import build_parser\n"
        "parser = build_parser()\n"
        "parser.format_help()\n"
        "[a.choices[c].format_help() for a in parser._subparsers._group_actions for c in a.choices]"
    )
    assert _loaded(_modules_after(code), HEAVY_FOR_HELP) == []


def test_a_calibration_imports_neither_scipy_stats_nor_the_service(tmp_path):
    from kinematics.geometry import PRESETS
    from kinematics.simulate import noise_for_level, simulate_campaign

    p = PRESETS["paper"]
    session = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=30, seed=2).session
    path = tmp_path / "s.json"
    path.write_text(json.dumps(session.to_dict()))
    code = (
        "from app.cli.main import main\n"
        f"assert main(['calibrate', {str(path)!r}, '-o', {str(tmp_path / 'r.json')!r}]) == 0\n"
    )
    assert _loaded(_modules_after(code), HEAVY_FOR_CALIBRATE) == []
