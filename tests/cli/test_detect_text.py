"""`detect`'s text: one line per collision with its detectors, joints, link and the
force or why there is none; an event at the end of the warm-up or over the whole log
is flagged."""

from __future__ import annotations

from ursafe.cli.detect_text import collision_line, summary
from ursafe.detection.specs import display_label


def _report(events, combined):
    return {
        "events": events,
        "combined": combined,
        "t_first": 0.0,
        "t_last": 20.0,
        "coverage": {"t_evaluated_from": 1.0},
    }


def _ev(label, t0, t1, joints=(2, 3)):
    return {"observer": label, "t_start": t0, "t_end": t1, "joints": list(joints)}


def test_one_line_with_detectors_link_and_force() -> None:
    comb = {
        **_ev("ndob+ndob:beta=5", 8.01, 8.2),
        "isolation": {"link": 4, "alternatives": [], "ambiguity": []},
        "force": {"peak": 151.7, "valid": True, "cond_at_peak": 3.14},
    }
    rep = _report([_ev("ndob", 8.01, 8.1), _ev("ndob:beta=5", 8.03, 8.2), _ev("ndob", 12, 13)],
                  [comb])  # fmt: skip
    line = collision_line(comb, rep)
    assert line.startswith("COLLISION at 8.010 s (ndob, ndob:beta=5): joints 2,3")
    assert "contact on link 4, |F| 152 N (cond 3.1)" in line
    assert "FLAG" not in line


def test_missing_force_says_why_and_the_setting() -> None:
    comb = {
        **_ev("ndob", 5.0, 5.1),
        "isolation": {"link": 2, "alternatives": [3], "ambiguity": []},
        "force": {
            "peak": 12.0,
            "valid": False,
            "note": "isolated link 2 is before the contact link 7",
        },
    }
    line = collision_line(comb, _report([_ev("ndob", 5.0, 5.1)], [comb]))
    assert "contact on link 2 (or 3)" in line
    assert "no force: isolated link 2 is before the contact link 7" in line
    assert "[isolation] contact_link" in line


def test_warm_up_and_whole_log_events_are_flagged() -> None:
    comb = {**_ev("momentum", 1.004, 19.9, joints=range(1, 7)), "force": None}
    line = collision_line(comb, _report([_ev("momentum", 1.004, 19.9)], [comb]))
    assert "FLAG: starts at the end of the warm-up" in line
    assert "FLAG: covers the whole log" in line
    assert "no force (the model's kinematics do not match the log)" in line


def test_a_label_prints_the_parameters_it_does_not_say() -> None:
    """The tuning always, other parameters when not the observer's default, derived ones
    (the NDOB's computed xi, sigma2) never; a spec's own parameters are in the label."""
    ndob = {"beta": 30.0, "xi": 3.2, "sigma2": 1.1}
    assert display_label("ndob", ndob) == "ndob (beta=30)"
    assert display_label("ndob", {**ndob, "beta": 12.5}) == "ndob (beta=12.5)"
    assert display_label("ndob:beta=5", {**ndob, "beta": 5}) == "ndob:beta=5"
    assert display_label("ndob@dynamic", ndob) == "ndob@dynamic (beta=30)"
    gains = [90.0, 50.0, 50.0, 90.0, 90.0, 40.0]
    assert display_label("momentum", {"gain": gains}) == "momentum (gain=[90,50,50,90,90,40])"
    kalman = {"Q_p": [0.01] * 6, "Q_tau": [1000.0] * 6, "R_qd": [1e-4] * 6, "P0_tau": [1.0] * 6}
    assert display_label("kalman", kalman) == "kalman (Q_tau=1000)"
    assert display_label("kalman", {**kalman, "R_qd": [0.001] * 6}) == (
        "kalman (Q_tau=1000, R_qd=0.001)"
    )
    assert display_label("bandpass", {"low": 1.0, "high": 60.0}) == "bandpass (low=1, high=60)"
    for label in ("ur", "ndob+ndob:beta=5", "combined"):
        assert display_label(label, ndob) == label
    assert display_label("ndob", None) == "ndob"


def test_detect_text_names_the_default_tuning() -> None:
    comb = {**_ev("ndob+ndob:beta=5", 8.01, 8.2), "isolation": {"link": 4}, "force": None}
    rep = {
        **_report(
            [
                {**_ev("ndob", 8.01, 8.1), "peak": 40.0, "peak_joint": 3},
                {**_ev("ndob:beta=5", 8.03, 8.2), "peak": 30.0, "peak_joint": 3},
            ],
            [comb],
        ),
        "log": "hard.h5",
        "n_samples": 10,
        "detectors": {
            "ndob": {"params": {"beta": 30.0, "xi": 1.0, "sigma2": 2.0}, "n_events": 1},
            "ndob:beta=5": {"params": {"beta": 5, "xi": 1.0, "sigma2": 2.0}, "n_events": 1},
        },
        "coverage": None,
        "first_detection": 8.01,
    }
    lines = summary(rep)
    assert "  ndob (beta=30): 1 event(s)" in lines and "  ndob:beta=5: 1 event(s)" in lines
    assert any(ln.startswith("    ndob (beta=30): t = 8.010 .. 8.100 s") for ln in lines)
    assert collision_line(comb, rep).startswith(
        "COLLISION at 8.010 s (ndob (beta=30), ndob:beta=5): joints 2,3"
    )
