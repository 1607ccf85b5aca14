"""The condition-term verdict's rates, and the Markdown of ``subcal bench verdicts`` (see :mod:`benchmarks.verdicts`)."""

from __future__ import annotations

import numpy as np

from factors.options import CalibrationOptions
from factors.solve.pipeline import calibrate
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level
from kinematics.simulate_conditions import simulate_conditions_campaign

PROTOCOL = ((20.0, 15.0), (45.0, 5.0), (70.0, 20.0), (88.0, 10.0))
BOTH = CalibrationOptions(terms=["gravity", "thermal"])


def term_rates(trials: int) -> dict:
    """Per term: share reported supported when the truth has it (1 - miss) and when it has none (false alarm)."""
    paper = PRESETS["paper"]
    out: dict = {}
    for label, terms in (("with terms", ("gravity", "thermal")), ("without terms", ())):
        supported = []
        for k in range(trials):
            c = simulate_conditions_campaign(
                paper.geometry, paper.workspace, noise_for_level("mid"), PROTOCOL, seed=900 + k, terms=terms
            )
            r = calibrate(c.sessions, BOTH)
            supported.append([t.supported for t in r.conditions.tests])
        out[label] = {
            "gravity": float(np.mean([s[0] for s in supported])),
            "thermal": float(np.mean([s[1] for s in supported])),
        }
    return out


def _share(values) -> str:
    return f"{100 * np.mean(values):.0f} %" if len(values) else "-"


def _usable_rows(cells: dict) -> list[str]:
    rows = [
        "| preset | scenario | said usable | fit for use | false alarm (usable, not fit) | miss (not usable, fit) "
        "| fit for the covariance's claim | false alarm against it |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for preset, scenarios in cells.items():
        for name, outs in scenarios.items():
            said = [o["usable"] for o in outs]
            fit = [o["fit"] for o in outs]
            false = [o["usable"] for o in outs if not o["fit"]]
            miss = [not o["usable"] for o in outs if o["fit"]]
            covariance = [o["fit_covariance"] for o in outs]
            false_covariance = [o["usable"] for o in outs if not o["fit_covariance"]]
            rows.append(
                f"| {preset} | {name} | {_share(said)} | {_share(fit)} | {_share(false)} | {_share(miss)} "
                f"| {_share(covariance)} | {_share(false_covariance)} |"
            )
    return rows


def _binary_rows(cells: dict, extras: tuple[tuple[str, str], ...] = ()) -> list[str]:
    """Rows of a yes/no verdict against its truth; ``extras``: (column title, key of a per-trial flag) shares."""
    head = "| preset | scenario | truth | said | wrong |" + "".join(f" {title} |" for title, _ in extras)
    rows = [head, "|---|---|---|---|---|" + "---|" * len(extras)]
    for preset, scenarios in cells.items():
        for name, outs in scenarios.items():
            truth = outs[0]["truth"]
            said = [o["said"] for o in outs]
            wrong = [o["said"] != o["truth"] for o in outs]
            more = "".join(f" {_share([o.get(key, False) for o in outs])} |" for _, key in extras)
            rows.append(f"| {preset} | {name} | {truth} | {_share(said)} | {_share(wrong)} |{more}")
    return rows


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    cells = r["cells"]
    lines = [
        "## Verdicts: how often each word subcal prints is wrong",
        "",
        f"`subcal bench verdicts --trials {r['trials']}` on {r['machine']}: {r['trials']} seeded trials per preset and "
        "scenario (benchmarks/verdicts.py says how each truth is known). Refused input counts as not usable.",
        "",
        "### usable (the quality gate)",
        "",
        *_usable_rows(cells["usable"]),
        "",
        "### converged",
        "",
        *_binary_rows(cells["converged"]),
        "",
        "### changed (drift), the slipped leg named, and cannot tell (a model fails its adequacy checks)",
        "",
        *_binary_rows(cells["changed"], extras=(("leg named", "named"), ("cannot tell", "cannot_tell"))),
        "",
        "### outlier (per sample, 5-sigma impulses on 5 % of the components)",
        "",
        "| preset | false alarms (clean samples flagged) | misses (spoiled samples not flagged) |",
        "|---|---|---|",
    ]
    for preset, scenarios in cells["outlier"].items():
        outs = next(iter(scenarios.values()))
        clean, false = sum(o["clean"] for o in outs), sum(o["false"] for o in outs)
        spoiled, missed = sum(o["spoiled"] for o in outs), sum(o["missed"] for o in outs)
        lines.append(
            f"| {preset} | {false} of {clean} ({100 * false / max(clean, 1):.1f} %) | "
            f"{missed} of {spoiled} ({100 * missed / max(spoiled, 1):.1f} %) |"
        )
    t = r["terms"]
    lines += [
        "",
        "### supported (condition terms, paper protocol of `bench conditions`)",
        "",
        "| truth | gravity reported supported | thermal reported supported |",
        "|---|---|---|",
        f"| with both terms (1 - miss rate) | {100 * t['with terms']['gravity']:.0f} % | "
        f"{100 * t['with terms']['thermal']:.0f} % |",
        f"| without terms (false-alarm rate) | {100 * t['without terms']['gravity']:.0f} % | "
        f"{100 * t['without terms']['thermal']:.0f} % |",
    ]
    if "leg_terms" in r:
        lines += [
            "",
            f"### supported (the leg terms, one session of 50 poses in a random order, {r['leg_term_trials']} "
            "trials per row)",
            "",
            "| term | machine | reported supported |",
            "|---|---|---|",
            *(
                f"| {term} | {'without the error (false-alarm rate)' if size == '0' else f'{size} mm (1 - miss rate)'}"
                f" | {100 * share:.0f} % |"
                for term, sizes in r["leg_terms"].items()
                for size, share in sizes.items()
            ),
        ]
    return "\n".join(lines)
