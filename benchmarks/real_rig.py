"""``subcal bench realrig``: robustness on real-rig conditions (BENCHMARKS.md, "real-rig robustness").

* Declared-noise sweep on the paper protocol (scale 1, mid noise, +- = 3 sigma):
  noise declared x0.5 and x2, together and per group, with the noise learned
  (default) and with the declared noise kept: accuracy, predicted/actual RMS,
  false rejections, impulse recall.
* Quality gate cases: a good session, angles in radians (small workspace),
  half the samples' positions off by ~2 mm; an input refused before solving
  (exit 2, 422) counts as not usable, its message the reason.
* Tolerance priors: calibrate at 1/10 of the workspace, validate over all of it,
  against the Bayesian bound with the same prior.
* The large-stroke preset measured by a tracker 200 mm off and rotated, legs as
  encoder counts, noise declared 2x: tracker-frame command accuracy against the
  Cramer-Rao bound of the joint problem; and re-registration of a moved tracker.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import gtsam
import numpy as np

from benchmarks.common import emit, machine
from factors.options import CalibrationOptions, PriorSigmas
from factors.problem.core import State
from factors.problem.tracker_frame import TrackerFrameProblem
from factors.solve.pipeline import calibrate
from kinematics.bound import bayesian_covariance, expected_validation_errors, pose_sensitivity
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import PRESETS
from kinematics.inverse import leg_lengths
from kinematics.metrics import commanded_pose_errors, pose_errors
from kinematics.parameters import ParameterLayout
from kinematics.session import Noise, Session
from kinematics.simulate import add_measurement_noise, latin_hypercube_poses, noise_for_level, simulate_campaign
from kinematics.transforms import invert, matrix_pose, pose_matrix

PAPER = PRESETS["paper"]
RIG = PRESETS["large-stroke"]
RIG_NOISE = Noise(position_mm=0.05, orientation_deg=0.005)
COUNTS_PER_MM = 2000.0
ZERO_MM = 600.0
SWEEP = {
    "declared right": (1.0, 1.0),
    "declared x0.5": (0.5, 0.5),
    "declared x2": (2.0, 2.0),
    "position x0.5, orientation x2": (0.5, 2.0),
    "position x2, orientation x0.5": (2.0, 0.5),
}


def rig_tracker_campaign(seed: int, n_samples: int = 60):
    """The large-stroke rig measured by a tracker ~200 mm off and rotated a few degrees (3 % impulses).

    Returns (campaign, truth, theta, base_T_tracker, platform_T_target, legs (mm), measured tracker poses).
    """
    c = simulate_campaign(
        RIG.geometry, RIG.workspace, RIG_NOISE, n_samples=n_samples, seed=seed, impulse_probability=0.03
    )
    rng = np.random.default_rng(seed)
    X = pose_matrix(np.r_[150.0, -120.0, 60.0, np.deg2rad(rng.uniform(-4, 4, 3))])
    Y = pose_matrix(np.r_[10.0, -5.0, -60.0, np.deg2rad(rng.uniform(-1, 1, 3))])
    M = invert(X) @ pose_matrix(c.calibration_poses) @ Y
    measured, _ = add_measurement_noise(matrix_pose(M), RIG_NOISE, np.random.default_rng(seed + 7), 0.03)
    # the tracker-frame metric is gauge-invariant, so the truth need not satisfy the gauge
    return c, c.truth, c.true_parameters, X, Y, c.session.leg_lengths, measured


def counts_document(legs: np.ndarray, poses: np.ndarray, declared: Noise) -> dict:
    """A tracker-frame Session document of the rig with the legs as encoder counts."""
    doc = Session(RIG.geometry, declared, legs, poses, frame="tracker").to_dict()
    doc["legs"] = {"unit": "count", "scale_mm_per_unit": [1 / COUNTS_PER_MM] * 6, "zero_mm": [ZERO_MM] * 6}
    for sample, l in zip(doc["samples"], legs, strict=True):
        sample["leg_lengths"] = ((l - ZERO_MM) * COUNTS_PER_MM).tolist()
    return doc


def tracker_command_errors(model, X_est, Y_est, truth, X, Y, targets) -> np.ndarray:
    """(N,) position error (mm) of targets commanded in the tracker frame, reached by the true machine."""
    M_target = invert(X) @ pose_matrix(targets) @ Y
    commanded = matrix_pose(X_est @ M_target @ invert(Y_est))
    reached = forward_kinematics(truth, leg_lengths(model, commanded), initial=commanded).poses
    return pose_errors(matrix_pose(invert(X) @ pose_matrix(reached) @ Y), matrix_pose(M_target))[0]


def tracker_bound(theta, X, Y, legs, measured, targets, draws: int = 2000) -> float:
    """Cramer-Rao mean tracker-frame command position error (mm) of a rig design (joint problem)."""
    session = Session(RIG.geometry, RIG_NOISE, legs, measured, frame="tracker")
    problem = TrackerFrameProblem(session, ParameterLayout(), None)
    state = State(theta, (gtsam.Pose3(X), gtsam.Pose3(Y)))
    problem.set_noise(RIG_NOISE, state)
    H, _, _ = problem.information(state, np.ones((session.n_samples, 6)))  # data and gauge
    cov = np.linalg.inv(H)
    truth = RIG.geometry.with_parameters(theta)
    M_target = invert(X) @ pose_matrix(targets) @ Y

    def error(delta):
        s = state.retract(delta)
        Xe, Ye = (p.matrix() for p in s.poses)
        commanded = matrix_pose(Xe @ M_target @ invert(Ye))
        model = RIG.geometry.with_parameters(s.theta)
        reached = forward_kinematics(truth, leg_lengths(model, commanded), initial=commanded).poses
        return (invert(X) @ pose_matrix(reached) @ Y)[:, :3, 3] - M_target[:, :3, 3]

    n = cov.shape[0]
    eps = np.r_[np.full(theta.size, 1e-3), np.full(n - theta.size, 1e-6)]
    columns = [(error(np.eye(n)[k] * eps[k]) - error(-np.eye(n)[k] * eps[k])) / (2 * eps[k]) for k in range(n)]
    S = np.stack(columns, -1)
    evals, evecs = np.linalg.eigh(cov)
    d = np.random.default_rng(0).standard_normal((draws, n)) @ (evecs * np.sqrt(np.clip(evals, 0, None))).T
    return float(np.linalg.norm(np.einsum("tij,dj->tdi", S, d), axis=-1).mean())


def noise_sweep(trials: int) -> dict:
    """The declared-noise sweep, learned and declared noise side by side (paired trials)."""
    out = {}
    for learn in (True, False):
        stats = {k: {"rms": [], "predicted": [], "false": [], "recall": []} for k in SWEEP}
        for t in range(trials):
            c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid", 3), seed=500 + t)
            S = pose_sensitivity(c.truth, c.validation_poses)[:, :3]
            for name, (fp, fo) in SWEEP.items():
                n = c.session.noise
                declared = replace(n, position_mm=n.position_mm * fp, orientation_deg=n.orientation_deg * fo)
                r = calibrate(replace(c.session, noise=declared), CalibrationOptions(estimate_noise=learn))
                pos, _ = commanded_pose_errors(r.model, c.truth, c.validation_poses)
                stats[name]["rms"].append(float(np.sqrt(np.mean(pos**2))))
                stats[name]["predicted"].append(float(np.sqrt(np.mean(np.einsum("nij,jk,nik->n", S, r.covariance, S)))))
                rejected = r.weights == 0
                stats[name]["false"].append(float(rejected[~c.calibration_impulses].mean()))
                stats[name]["recall"].append(float(rejected[c.calibration_impulses].mean()))
        out["learned" if learn else "declared"] = {
            k: {m: float(np.mean(v)) for m, v in s.items()} for k, s in stats.items()
        }
    return out


def gate_cases() -> list[dict]:
    """Quality-gate verdicts on a good session and three broken ones."""
    c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid", 3), n_samples=30, scale=0.1, seed=3)
    radians = c.session.poses.copy()
    radians[:, 3:] = np.deg2rad(radians[:, 3:])
    corrupted = c.session.poses.copy()
    corrupted[::2, :3] += np.random.default_rng(1).normal(0, 2.0, (15, 3))
    cases = [
        ("good session (30 samples, scale 1/10)", c.session),
        ("angles in radians (small workspace)", replace(c.session, poses=radians)),
        ("half the samples' positions off by ~2 mm", replace(c.session, poses=corrupted)),
    ]
    out = []
    for label, session in cases:
        try:
            r = calibrate(session)
        except InputError as exc:  # refused before solving: nothing estimated, nothing rejected
            out.append({"case": label, "usable": False, "rejected_share": None, "reasons": [f"refused: {exc}"]})
            continue
        out.append(
            {
                "case": label,
                "usable": r.usable,
                "rejected_share": r.quality.rejected_share,
                "reasons": list(r.quality.reasons),
            }
        )
    return out


def tolerance_prior(trials: int) -> dict:
    """Calibrate at 1/10, validate over the full workspace: default prior vs the true tolerance vs Bayesian bound."""
    sigma = 2 / np.sqrt(12)
    tolerance = CalibrationOptions(
        priors=PriorSigmas(platform_joints_mm=sigma, base_joints_mm=sigma, length_offsets_mm=sigma)
    )
    default, matched, bound = [], [], []
    for t in range(trials):
        c = simulate_campaign(PAPER.geometry, PAPER.workspace, noise_for_level("mid", 3), scale=0.1, seed=1 + t)
        full = latin_hypercube_poses(PAPER.workspace, PAPER.geometry.home_pose, 30, 1.0, np.random.default_rng(t))
        default.append(commanded_pose_errors(calibrate(c.session).model, c.truth, full)[0].mean())
        matched.append(commanded_pose_errors(calibrate(c.session, tolerance).model, c.truth, full)[0].mean())
        cov = bayesian_covariance(c.truth, c.calibration_poses, c.session.noise, sigma)
        bound.append(expected_validation_errors(c.truth, full, cov, n_draws=2000, seed=t)[0].mean())
    return {
        "default_mm": float(np.mean(default)),
        "tolerance_mm": float(np.mean(matched)),
        "bayesian_bound_mm": float(np.mean(bound)),
    }


def rig(trials: int) -> dict:
    """The large-stroke rig, tracker frame, counts, noise declared 2x: error against the bound; re-registration."""
    from factors.result.registration import reregister

    errors, bounds = [], []
    for seed in range(11, 11 + trials):
        c, truth, theta, X, Y, legs, measured = rig_tracker_campaign(seed)
        declared = replace(RIG_NOISE, position_mm=0.1, orientation_deg=0.01)
        r = calibrate(Session.from_dict(counts_document(legs, measured, declared)))
        reg = r.registration
        errors.append(
            tracker_command_errors(
                r.model, reg.base_T_tracker, reg.platform_T_target, truth, X, Y, c.validation_poses
            ).mean()
        )
        bounds.append(tracker_bound(theta, X, Y, legs, measured, c.validation_poses))
    c, truth, _, X, Y, legs, measured = rig_tracker_campaign(21)
    r = calibrate(Session(RIG.geometry, RIG_NOISE, legs, measured, frame="tracker"))
    X2 = pose_matrix(np.r_[200.0, 80.0, -40.0, np.deg2rad([1.0, -2.0, 1.5])]) @ X
    M2 = invert(X2) @ pose_matrix(c.validation_poses) @ Y
    day2_poses, _ = add_measurement_noise(matrix_pose(M2), RIG_NOISE, np.random.default_rng(5), 0.0)
    day2 = Session(RIG.geometry, RIG_NOISE, leg_lengths(truth, c.validation_poses), day2_poses, frame="tracker")
    fit = reregister(r, day2)
    return {
        "trials": trials,
        "error_mm": float(np.mean(errors)),
        "bound_mm": float(np.mean(bounds)),
        "reregistration": {"before_mm": fit.leg_rms_before_mm, "after_mm": fit.leg_rms_after_mm},
    }


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    lines = [
        "## Real-rig robustness (`subcal bench realrig`)",
        "",
        f"Machine: {r['machine']}. Paper protocol (scale 1, mid noise, +- = 3 sigma, 5 % impulses) unless said; "
        f"{r['trials']} paired trials.",
        "",
        "Declared-noise sweep: RMS validation position error (relative to the correctly declared run), predicted / "
        "actual RMS from the covariance, false rejections of clean components, impulse recall.",
        "",
        "| declared noise | learned (default) | pred / actual | false rej. | recall | declared kept | pred / actual | false rej. |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    learned, declared = r["sweep"]["learned"], r["sweep"]["declared"]
    ref_l, ref_d = learned["declared right"]["rms"], declared["declared right"]["rms"]
    for name in SWEEP:
        a, b = learned[name], declared[name]
        lines.append(
            f"| {name} | {a['rms']:.4f} mm ({a['rms'] / ref_l:.2f}x) | {a['predicted'] / a['rms']:.2f} | "
            f"{100 * a['false']:.2f} % | {100 * a['recall']:.1f} % | {b['rms']:.4f} mm ({b['rms'] / ref_d:.2f}x) | "
            f"{b['predicted'] / b['rms']:.2f} | {100 * b['false']:.2f} % |"
        )
    lines += ["", "Quality gate (default limits: 20 % rejected components, rank, convergence, noise within 10x):", ""]
    lines += ["| case | verdict | rejected | reasons |", "|---|---|---:|---|"]
    for g in r["gate"]:
        reasons = "; ".join(g["reasons"]) or "-"
        rejected = "-" if g["rejected_share"] is None else f"{100 * g['rejected_share']:.0f} %"
        lines.append(f"| {g['case']} | {'usable' if g['usable'] else 'NOT usable'} | {rejected} | {reasons} |")
    p = r["prior"]
    lines += [
        "",
        f"Tolerance priors: calibrate at 1/10 of the workspace, validate over all of it ({r['trials']} trials): "
        f"default 10 mm prior {p['default_mm']:.4f} mm, prior matched to the true U(-1, 1) mm tolerance "
        f"(sigma 0.577 mm) {p['tolerance_mm']:.4f} mm, Bayesian bound with that prior {p['bayesian_bound_mm']:.4f} mm "
        f"(ratio {p['tolerance_mm'] / p['bayesian_bound_mm']:.2f}; target <= 1.1).",
    ]
    g = r["rig"]
    lines += [
        "",
        f"Large-stroke preset (legs 650-920 mm, poses to +-330 mm and +-15 deg), tracker 200 mm off and rotated, legs as "
        f"encoder counts, noise declared 2x, 3 % impulses, {g['trials']} trials: tracker-frame command error "
        f"{g['error_mm']:.4f} mm against the Cramer-Rao bound of the joint problem {g['bound_mm']:.4f} mm "
        f"(ratio {g['error_mm'] / g['bound_mm']:.2f}; target <= 1.2).",
        f"Re-registration after the tracker moved 200 mm and 2 deg: leg RMS {g['reregistration']['before_mm']:.2f} mm "
        f"with the old registration, {g['reregistration']['after_mm']:.4f} mm after re-fitting only the tracker's pose.",
    ]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    trials = 2 if args.quick else min(args.trials, 20)
    r = {
        "machine": machine(),
        "trials": trials,
        "sweep": noise_sweep(trials),
        "gate": gate_cases(),
        "prior": tolerance_prior(trials),
        "rig": rig(2 if args.quick else 12),
    }
    return emit(args, "realrig", r, markdown(r))
