"""CLI: ``ursafe payload``, the payload estimated from a motion and checked against its setting."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import click

from ursafe.cli.common import handle_errors, load_cli_config, progress
from ursafe.cli.options import FILE, config_option, json_flag, report


def _vec(v: Iterable[float], fmt: str = "{:.4f}") -> str:
    return "(" + ", ".join(fmt.format(float(x)) for x in v) + ")"


@click.command("payload")
@click.argument("log", type=FILE)
@click.option(
    "--model", "model_path", required=True, type=FILE, help="The identified model.json (unloaded)."
)
@click.option(
    "--declared-mass",
    type=click.FloatRange(min=0.0),
    default=None,
    metavar="KG",
    help="The payload mass set on the controller [kg]. Default: the log's payload_mass "
    "(an HDF5 log; a CSV log declares none).",
)
@click.option(
    "--declared-com",
    default=None,
    metavar="X,Y,Z",
    help="The payload's centre of mass set on the controller, tool0 frame [m]. Default: "
    "the log's payload_com.",
)
@click.option(
    "--mass-tol",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    metavar="KG",
    help="A mass difference below this is not material [kg] (default 0.1, or --mass-rel-tol"
    " of the declared mass if larger).",
)
@click.option(
    "--mass-rel-tol",
    type=click.FloatRange(min=0.0, max=1.0, max_open=True),
    default=None,
    metavar="FRACTION",
    help="Material mass difference as a fraction of the declared mass (default 0.05).",
)
@click.option(
    "--com-tol",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    metavar="M",
    help="A centre-of-mass distance below this is not material [m] (default 0.01).",
)
@click.option(
    "--significance",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    metavar="Z",
    help="A difference is significant beyond Z standard deviations (default 3).",
)
@config_option("sections [processing], for a raw log when model.json records none")
@json_flag("Print the estimate, the comparison and the diagnostics as JSON on stdout.")
@handle_errors
def payload_cmd(
    log: Path,
    model_path: Path,
    declared_mass: float | None,
    declared_com: str | None,
    mass_tol: float | None,
    mass_rel_tol: float | None,
    com_tol: float | None,
    significance: float | None,
    config: Path | None,
    as_json: bool,
) -> None:
    """Estimate the payload (mass, centre of mass, inertia where excited) and check its setting.

    LOG is a short motion with the payload on (HDF5, UR CSV or RTDE CSV; a raw log is
    processed with the model's processing settings); the identified model of the robot
    without payload gives the rest. The estimate (with standard deviations) is compared
    with the payload the log declares (payload_mass, payload_com) or --declared-mass /
    --declared-com: consistent, wrong (with the difference and its significance),
    inconclusive, or not declared. Exit 0 for every verdict; 4 for bad input.
    """
    import dataclasses

    from ursafe.estimation.model_file import load_model
    from ursafe.estimation.payload_check import (
        PayloadCheckSettings,
        check_payload,
        declared_payload,
    )
    from ursafe.estimation.payload_pair import parse_com
    from ursafe.experiment.importers import load_any_log
    from ursafe.settings import Settings

    cfg = load_cli_config(config)
    over = {
        k: v
        for k, v in (
            ("mass_tol", mass_tol),
            ("mass_rel_tol", mass_rel_tol),
            ("com_tol", com_tol),
            ("z", significance),
        )
        if v is not None
    }
    settings = dataclasses.replace(PayloadCheckSettings(), **over)
    com = parse_com(declared_com, "--declared-com")
    model = load_model(model_path)
    lg, notes = load_any_log(log)
    for note in notes:
        progress(f"{log}: {note}")
    # an HDF5 log always declares (payload_mass 0 = none); an imported CSV log only
    # when its importer found payload fields
    imported = log.suffix.lower() == ".csv" or bool(notes)
    found = float(lg.payload_mass or 0.0) > 0 or "payload_com" in (lg.attrs or {})
    where = str(log)
    declared, com_known, source = declared_payload(
        lg, where, declared_mass, com, log_declares=not imported or found
    )
    res = check_payload(
        model,
        lg,
        where,
        declared,
        com_known,
        source,
        settings,
        processing=Settings.from_config(cfg).processing,
        say=progress,
    )
    if as_json:
        report(True, {"model": str(model_path), **res.to_dict()})
        return
    d = res.diagnostics
    lines = [
        f"{log}: payload estimated from {d['samples']} samples ({d['duration']:.1f} s)"
        f" with {model_path}",
        f"  mass            {res.mass:.3f} ± {res.mass_std:.3f} kg",
    ]
    if res.com is not None and res.com_std is not None:
        lines.append(f"  centre of mass  {_vec(res.com)} ± {_vec(res.com_std)} m (tool0)")
    elems = res.inertia_elements()
    if any(ok for *_, ok in elems):
        parts = [
            f"{name} {v:.4f} ± {s:.4f}" if ok else f"{name} not identifiable"
            for name, v, s, ok in elems
        ]
        lines.append("  inertia about the CoM [kg m^2]: " + ", ".join(parts))
    for n in res.notes:
        lines.append(f"  note: {n}")
    if res.declared is None:
        lines.append("declared: nothing (give --declared-mass [--declared-com] to compare)")
    else:
        dc = _vec(res.declared.com, "{:.4g}") + " m" if res.declared_com_known else "?"
        what = "no payload" if res.declared.mass == 0 else f"{res.declared.mass:.4g} kg at {dc}"
        lines.append(f"declared ({res.declared_source}): {what}")
    lines.append(f"verdict: {res.verdict}")
    lines += [f"  {r}" for r in res.reasons]
    rms0 = d["rms_unloaded_model"]
    rms = d["rms_estimated_payload"]
    lines.append("  residual RMS per joint [N m]: unloaded model " + _vec(rms0, "{:.2f}"))
    if "rms_declared_payload" in d:
        lines.append(
            "                                with the declared payload "
            + _vec(d["rms_declared_payload"], "{:.2f}")
        )
    lines.append(
        "                                with the estimated payload " + _vec(rms, "{:.2f}")
    )
    report(False, None, lines)


COMMANDS: list[click.Command] = [payload_cmd]
