"""`detect`'s text: one line per collision with its detectors, joints, link and the
force or why there is none; an event at the end of the warm-up or over the whole log
is flagged."""

from __future__ import annotations

from ursafe.cli.detection import collision_line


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
