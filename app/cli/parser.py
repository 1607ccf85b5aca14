"""The ``subcal`` command line's arguments (declarative; the commands: :mod:`app.cli.commands` and one module
per command group)."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable

NOISE_LEVELS = ("high", "low", "mid")
# kinematics.backlash.APPROACHES, spelled here so that the parser imports no numpy (tests/app/cli/test_start_up.py)
APPROACHES = ("sequence", "below", "above", "none")
DEFAULT_APPROACH = "sequence"


def parser(commands: dict[str, Callable[[argparse.Namespace], int]]) -> argparse.ArgumentParser:
    """The argparse parser of all subcommands; ``commands`` maps each name to its function.

    One small function per subcommand declares its arguments beside its help text.
    """
    parser = argparse.ArgumentParser(prog="subcal", description="Stewart-platform actuator calibration (mm, deg).")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, declare in SUBCOMMANDS:
        declare(sub, commands[name])
    return parser


def _presets(sub, fn) -> None:
    """``subcal presets``: list geometry presets."""
    p = sub.add_parser("presets", help="list geometry presets")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=fn)


def _kinematics_command(sub, fn, name: str, help_text: str, data: tuple[str, str]) -> None:
    """``subcal ik`` / ``subcal fk``: the model, the data (``(flag, its document)``), the limits and conditions."""
    p = sub.add_parser(name, help=help_text)
    p.add_argument("--model", required=True, help="Geometry or Result file, or a preset name")
    p.add_argument(data[0], required=True, help=data[1])
    p.add_argument("--allow-outside-limits", action="store_true", help="experts: skip the declared stroke/workspace")
    p.add_argument("--elevation-deg", type=float, help="command at this elevation (a model with condition terms)")
    p.add_argument("--temperature-c", type=float, help="... and this temperature (degrees Celsius)")
    p.add_argument(
        "--approach",
        choices=APPROACHES,
        default=DEFAULT_APPROACH,
        help="a model with the backlash term: how each leg reaches its command (default: sequence, the rows in "
        "order, each leg from its previous command, as the calibration took its samples)",
    )
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=fn)


def _ik(sub, fn) -> None:
    """``subcal ik``: inverse kinematics: poses (mm, deg) -> leg lengths (mm)."""
    data = ("--poses", '{"poses": [[x, y, z, roll, pitch, yaw], ...]}')
    _kinematics_command(sub, fn, "ik", "inverse kinematics: poses (mm, deg) -> leg lengths (mm)", data)


def _fk(sub, fn) -> None:
    """``subcal fk``: forward kinematics: leg lengths (mm) -> poses (mm, deg)."""
    data = ("--leg-lengths", '{"leg_lengths": [[l1, ..., l6], ...]}')
    _kinematics_command(sub, fn, "fk", "forward kinematics: leg lengths (mm) -> poses (mm, deg)", data)


def _simulate(sub, fn) -> None:
    """``subcal simulate``: simulate a measurement session (docs/formats.md, accuracy protocol)."""
    p = sub.add_parser("simulate", help="simulate a measurement session (docs/formats.md, accuracy protocol)")
    p.add_argument("--preset", default="paper")
    p.add_argument("--samples", type=int, default=50)
    p.add_argument("--validation-samples", type=int, default=30)
    p.add_argument("--scale", type=float, default=1.0, help="workspace scale (1, 0.5, 0.2, 0.1)")
    p.add_argument("--noise-level", choices=NOISE_LEVELS, default="mid")
    p.add_argument("--sigma-reading", type=int, choices=(3, 1), default=3, help='the paper\'s "+-" is this many sigma')
    p.add_argument("--impulse-probability", type=float, default=0.05)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", default="-")
    p.add_argument("--truth", help="write the true parameters and geometry here")
    p.add_argument("--truth-in", help="simulate this machine again (a --truth file): another campaign of it")
    p.add_argument("--poses", help='measure at these poses ({"poses": [[6] ...]}, e.g. from subcal design)')
    p.add_argument(
        "--actuator-errors",
        help='a machine whose legs err: a file {"actuator_errors": [{"kind": "backlash", "size": 0.03}, ...]} '
        "(docs/live-campaign.md, Simulated machines); the commands are sent in sample order",
    )
    p.add_argument(
        "--tracker-pose",
        help="write a tracker-frame session: base_T_tracker as x,y,z,roll,pitch,yaw (mm, deg)",
    )
    p.add_argument("--target-pose", default="0,0,0,0,0,0", help="with --tracker-pose: platform_T_target")
    p.add_argument("--validation", help="write held-out validation samples here")
    p.add_argument(
        "--conditions",
        help="one machine at several conditions: elevation_deg:temperature_c per session, e.g. 20:15,45:5,70:20,88:10",
    )
    p.add_argument(
        "--held-out-conditions",
        default="30:12,60:18",
        help="with --conditions: conditions of the --validation sessions",
    )
    p.add_argument(
        "--true-terms", default="gravity,thermal", help="with --conditions: condition terms the machine has ('' none)"
    )
    p.set_defaults(fn=fn)


def _calibrate(sub, fn) -> None:
    """``subcal calibrate``: estimate the parameters of one session, or of several together."""
    p = sub.add_parser("calibrate", help="estimate the parameters of one session, or of several together")
    p.add_argument("session", nargs="+", help="Session JSON files (or .csv, or - for stdin): one actuator")
    p.add_argument(
        "--terms",
        help="terms to estimate, comma-separated: the condition terms gravity, gravity-statics, thermal, "
        "thermal-plates (sessions need conditions) and the leg terms backlash (samples in commanded order), pitch "
        "(with --pitch-lead-mm), stroke; auto: chosen by how well they predict held-out data",
    )
    p.add_argument("--pitch-lead-mm", type=float, help="the lead screws' lead (mm): the pitch term's period")
    p.add_argument(
        "--materials",
        help="legs=steel,base=aluminium,platform=aluminium: the expansion priors and plausible ranges "
        "(steel, aluminium, titanium, invar, cfrp)",
    )
    p.add_argument(
        "--share-base-T-tracker", action="store_true", help="tracker-frame sessions measured from one tracker position"
    )
    p.add_argument("-o", "--output", default="-")
    p.add_argument("--method", choices=("robust", "huber", "least-squares"), default="robust")
    p.add_argument("--prior-sigma-mm", type=float, default=10.0, help="0 switches the priors off")
    p.add_argument("--huber-k", type=float, default=None)
    p.add_argument("--scale-factors", action="store_true", help="48-parameter model: a length-scale error per leg")
    p.add_argument("--declared-noise", action="store_true", help="keep the declared noise (do not learn it)")
    p.add_argument("--no-quality-gate", action="store_true", help="report the gate's reasons but keep exit code 0")
    p.add_argument(
        "--required-accuracy-mm",
        type=float,
        help="mean command position error the use needs: the result says whether the prediction meets it",
    )
    p.add_argument(
        "--priors",
        help="tolerance priors, 1 sigma: platform_joints_mm=0.58,base_joints_mm=0.58,length_offsets_mm=0.58",
    )
    p.add_argument("--report", help="also write the HTML report here")
    p.add_argument("--validation", help="held-out Session to fill the result's validation block")
    p.add_argument("--truth", help="truth file: validation by the paper's metric")
    p.add_argument("--geometry", help="Geometry file or preset name: for CSV sessions and sessions without one")
    p.add_argument("--position-sigma-mm", type=float, help="for CSV sessions")
    p.add_argument("--orientation-sigma-deg", type=float, help="for CSV sessions")
    p.add_argument("--leg-sigma-mm", type=float, default=0.0, help="for CSV sessions")
    p.add_argument(
        "--csv-columns", help='for CSV exports: "l1=Leg 1,...,x=X,...,qw=Q0" (our name = the file\'s header)'
    )
    p.set_defaults(fn=fn)


def _validate(sub, fn) -> None:
    """``subcal validate``: accuracy of a model on held-out samples."""
    p = sub.add_parser("validate", help="accuracy of a model on held-out samples")
    p.add_argument("result", help="Result (or Geometry) file")
    p.add_argument("validation", help="validation Session file")
    p.add_argument("--truth", help="truth file: adds the paper's metric")
    p.add_argument("--reregister", action="store_true", help="tracker frame: re-fit the tracker's pose first")
    p.add_argument("--estimate-target", action="store_true", help="with --reregister: the target's pose too")
    p.add_argument(
        "--in-sample",
        action="store_true",
        help="accept samples the calibration used: stored as in_sample, not held out",
    )
    p.add_argument("-o", "--output", help="write the full validation document (per-sample errors) here")
    p.add_argument("--json", action="store_true", help="print the full document instead of the summary")
    p.set_defaults(fn=fn)


def _register(sub, fn) -> None:
    """``subcal register``: re-register a moved tracker: its pose for a new session, model fixed."""
    p = sub.add_parser("register", help="re-register a moved tracker: its pose for a new session, model fixed")
    p.add_argument("result", help="Result file of a tracker-frame calibration")
    p.add_argument("session", help="tracker-frame Session file (6 poses or more)")
    p.add_argument("--estimate-target", action="store_true", help="also re-estimate platform_T_target")
    p.add_argument("-o", "--output", default="-", help="the Result with the new registration")
    p.set_defaults(fn=fn)


def _report(sub, fn) -> None:
    """``subcal report``: self-contained HTML report of a Result."""
    p = sub.add_parser("report", help="self-contained HTML report of a Result")
    p.add_argument("result")
    p.add_argument("--previous", help="an earlier Result of the same actuator: adds a drift section")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=fn)


def _design(sub, fn) -> None:
    """``subcal design``: choose poses that identify the parameters best."""
    p = sub.add_parser("design", help="choose poses that identify the parameters best")
    p.add_argument("--preset", default="paper", help="a preset name (or use --model)")
    p.add_argument("--model", help="Geometry or Result file, or a preset name (overrides --preset)")
    p.add_argument("--samples", type=int, default=50)
    p.add_argument("--scale", type=float, default=1.0, help="workspace scale of the measurable region")
    p.add_argument("--criterion", choices=("d-optimal", "validation"), default="d-optimal")
    p.add_argument("--noise-level", choices=NOISE_LEVELS, default="mid")
    p.add_argument("--sigma-reading", type=int, choices=(3, 1), default=3)
    p.add_argument("--candidates", type=int, default=2000)
    p.add_argument("--stroke-min-mm", type=float)
    p.add_argument("--stroke-max-mm", type=float)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--conditions",
        action="store_true",
        help="also recommend the (elevation, temperature) conditions to measure at for --terms",
    )
    p.add_argument("--terms", default="gravity,thermal", help="with --conditions: the condition terms to estimate")
    p.add_argument(
        "--approach",
        choices=("as-designed", "both-sides"),
        default="as-designed",
        help="both-sides: measure each pose from below and from above (1 mm moves in z), so backlash is seen",
    )
    p.add_argument("--leg-terms", default="", help="design for these leg-space terms too: pitch,stroke,scale")
    p.add_argument("--elevation-range", default="20:88", help="with --conditions: min:max elevation, deg")
    p.add_argument("--temperature-range", default="5:20", help="with --conditions: min:max temperature, C")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=fn)


def _compare(sub, fn) -> None:
    """``subcal compare``: drift between two calibrations of one actuator."""
    p = sub.add_parser("compare", help="drift between two calibrations of one actuator")
    p.add_argument("a", help="earlier Result")
    p.add_argument("b", help="later Result")
    p.add_argument(
        "--threshold-mm",
        type=float,
        help="practical threshold on the mean command change (default: the larger predicted command error of the two)",
    )
    p.add_argument("--threshold-deg", type=float, help="the same for orientation")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=fn)


def _export(sub, fn) -> None:
    """``subcal export``: the calibrated model for a control system: json, csv, yaml (with sigmas) or the
    compensation table."""
    p = sub.add_parser(
        "export", help="the calibrated model for a control system: json, csv, yaml (with sigmas), compensation"
    )
    p.add_argument("result")
    p.add_argument("--format", choices=("json", "csv", "yaml", "compensation"), default="json")
    p.add_argument("--reference-pose", help="compensation: fit at x,y,z,roll,pitch,yaw (mm, deg; default home)")
    p.add_argument("-o", "--output", default="-")
    p.set_defaults(fn=fn)


def _history(sub, fn) -> None:
    """``subcal history``: an actuator's calibrations and corrections, from a server."""
    p = sub.add_parser("history", help="an actuator's calibrations and corrections, read from a subcal server")
    p.add_argument("actuator", help="the actuator's id or name")
    p.add_argument("--server", required=True, help="the service's URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", help="the API token (default: $SUBCAL_API_TOKEN)")
    p.add_argument("--json", action="store_true", help="print the documents instead of the table")
    p.set_defaults(fn=fn)


def _bench(sub, fn) -> None:
    """``subcal bench``: the benchmarks (BENCHMARKS.md)."""
    p = sub.add_parser(
        "bench",
        help="benchmarks: kinematics, speed, paper, service, memory, design, realrig, conditions, verdicts, adequacy, "
        "campaign, hardening, production, heldout, collimation",
        add_help=False,
    )
    p.add_argument("bench_args", nargs=argparse.REMAINDER)
    p.set_defaults(fn=fn)


def _serve(sub, fn) -> None:
    """``subcal serve``: run the REST service."""
    p = sub.add_parser("serve", help="run the REST service")
    p.add_argument("--host", default=os.environ.get("SUBCAL_HOST", "127.0.0.1"))
    p.add_argument("--port", type=int, default=int(os.environ.get("SUBCAL_PORT", "8000")))
    p.set_defaults(fn=fn)


def _worker(sub, fn) -> None:
    """``subcal worker``: run a job worker on the shared database."""
    p = sub.add_parser("worker", help="run a job worker on the shared database")
    p.set_defaults(fn=fn)


SUBCOMMANDS = (
    ("presets", _presets),
    ("ik", _ik),
    ("fk", _fk),
    ("simulate", _simulate),
    ("calibrate", _calibrate),
    ("validate", _validate),
    ("register", _register),
    ("report", _report),
    ("design", _design),
    ("compare", _compare),
    ("export", _export),
    ("campaign", lambda sub, fn: add_campaign_parser(sub, fn)),
    ("collimation", lambda sub, fn: add_collimation_parser(sub, fn)),
    ("table", lambda sub, fn: add_table_parser(sub, fn)),
    ("history", _history),
    ("bench", _bench),
    ("serve", _serve),
    ("worker", _worker),
)


def add_campaign_parser(sub, fn) -> None:
    """``subcal campaign start|add|next|finish|run``."""
    p = sub.add_parser("campaign", help="a live campaign: the next poses until the target accuracy is reached")
    actions = p.add_subparsers(dest="action", required=True)
    start = actions.add_parser("start", help="start a campaign file; prints the first poses")
    run = actions.add_parser("run", help="close the loop with the simulator (--simulate TRUTH)")
    for q in (start, run):
        q.add_argument("--preset", default="paper", help="the nominal geometry (or --model)")
        q.add_argument("--model", help="Geometry or Result file, or a preset name (overrides --preset)")
        q.add_argument("--target-position-mm", type=float, help="predicted mean position command error to reach")
        q.add_argument("--target-orientation-deg", type=float, help="... orientation, deg")
        # defaults: the plan's (factors/live/plan.py, their one definition)
        q.add_argument("--max-poses", type=int, help="samples at most (re-measurements count)")
        q.add_argument("--batch", type=int, help="poses suggested per step")
        q.add_argument(
            "--position-sigma-mm", type=float, help="the tracker's declared 1-sigma position noise, mm (as REST)"
        )
        q.add_argument("--orientation-sigma-deg", type=float, help="... its 1-sigma angle noise, deg")
        q.add_argument(
            "--noise-level",
            choices=("high", "low", "mid"),
            default="mid",
            help="without the sigmas: the paper's noise level, read with --sigma-reading",
        )
        q.add_argument("--sigma-reading", type=int, choices=(3, 1), default=3, help="the paper's +- as 3 or 1 sigma")
        q.add_argument("--frame", choices=("base", "tracker"), default="base")
        q.add_argument("-o", "--output", required=q is start, help="the campaign file to write")
    run.add_argument(
        "--simulate",
        required=True,
        metavar="TRUTH",
        help="the true machine: a Geometry, Result or truth file (with actuator_errors: backlash, pitch, ...), "
        "or 'random' (seeded parameters, +-1 mm)",
    )
    run.add_argument("--true-noise-factor", type=float, default=1.0, help="true noise / declared")
    run.add_argument("--impulses", type=float, default=0.0, help="probability per pose of a 5-sigma reading")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--result", help="also finish: write the batch calibration's Result here")
    add = actions.add_parser("add", help="add measured samples (a Session or {samples: [...]}); prints the answer")
    add.add_argument("campaign")
    add.add_argument("samples")
    nxt = actions.add_parser("next", help='print the poses to measure next ({"poses": [...]}, mm and deg)')
    nxt.add_argument("campaign")
    nxt.add_argument("-o", "--output", default="-")
    finish = actions.add_parser("finish", help="write the Session and calibrate it")
    finish.add_argument("campaign")
    finish.add_argument("--session", required=True, help="the Session file to write")
    finish.add_argument("-o", "--output", default="-", help="the Result")
    p.set_defaults(fn=fn)


def add_collimation_parser(sub, fn) -> None:
    """``subcal collimation fit|predict|simulate`` (docs/collimation.md)."""
    p = sub.add_parser("collimation", help="the pose that collimates the beam at elevation and temperature")
    actions = p.add_subparsers(dest="action", required=True)
    fit = actions.add_parser("fit", help="fit a collimation model to wavefront-sensor data (CSV or JSON)")
    fit.add_argument("data", help="rows of elevation_deg, temperature_c, [time], x_mm ... rz_deg (CSV or JSON)")
    fit.add_argument("-o", "--output", default="-", help="the model document")
    fit.add_argument("--terms", default="1,sin_el,cos_el,T", help="basis terms, comma-separated, or auto")
    fit.add_argument("--columns", help='CSV: our names to the file\'s headers, e.g. "z_mm=Focus,elevation_deg=EL"')
    fit.add_argument("--temperature-columns", help="CSV: several temperature columns, averaged (comma-separated)")
    fit.add_argument("--report", help="also write an HTML report (residuals, outliers, the fit's curves)")
    predict = actions.add_parser("predict", help="the collimated pose at an elevation and temperature, with 1-sigma")
    predict.add_argument("model")
    predict.add_argument("--elevation-deg", type=float, required=True)
    predict.add_argument("--temperature-c", type=float, required=True)
    predict.add_argument("--time", help="seconds or ISO 8601 (a model with a drift term; default: its data's end)")
    predict.add_argument("--json", action="store_true", help='{"x_mm": {"value": ..., "sigma": ...}, ...}')
    simulate = actions.add_parser("simulate", help="seeded collimation data with a known truth (CSV)")
    simulate.add_argument("-o", "--output", default="-")
    simulate.add_argument("--rows", type=int, default=120)
    simulate.add_argument("--seed", type=int, default=0)
    simulate.add_argument("--bad-share", type=float, default=0.02, help="share of bad wavefront solutions")
    simulate.add_argument("--confounded", action="store_true", help="temperature tracking time, and a drift")
    p.set_defaults(fn=fn)


def add_table_parser(sub, fn) -> None:
    """``subcal table``: the command table of a calibrated actuator and a collimation model."""
    p = sub.add_parser("table", help="leg lengths over elevations x temperatures (calibration + collimation)")
    p.add_argument("--model", required=True, help="the calibration Result (with or without condition terms)")
    p.add_argument("--collimation", required=True, help="the collimation model (subcal collimation fit)")
    p.add_argument("--elevations", required=True, help="start:stop:step or a,b,c (deg)")
    p.add_argument("--temperatures", required=True, help="start:stop:step or a,b,c (C)")
    p.add_argument("--time", help="seconds or ISO 8601, for a collimation model with a drift term")
    p.add_argument("-o", "--output", default="-", help="the table: .csv or .json by extension (stdout: CSV)")
    p.add_argument("--polynomial", help="also write the polynomial form per leg (JSON)")
    p.set_defaults(fn=fn)
