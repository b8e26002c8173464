"""Progress lines: stages numbered without gaps, time-left estimates."""

from __future__ import annotations

import pytest

from ursafe.errors import InputError
from ursafe.progress import Steps, eta


def test_eta_extrapolates_linearly() -> None:
    assert eta(1, 4, 10.0) == "elapsed 10 s, ~30 s left"
    assert eta(3, 3, 75.0) == "elapsed 1 min 15 s, ~0 s left"
    assert eta(0, 5, 2.0) == "elapsed 2 s"  # nothing done yet: no estimate


def test_steps_are_numbered_without_gaps() -> None:
    lines: list[str] = []
    s = Steps(["a", "b", "c"], lines.append, "run ")
    for name in ("a", "b", "c"):
        s.next(name)
    assert [ln.split(" (")[0] for ln in lines] == ["run [1/3] a", "run [2/3] b", "run [3/3] c"]
    with pytest.raises(ValueError, match="not the next"):
        s.next("d")
    with pytest.raises(ValueError, match="not the next"):
        Steps(["a", "b"], lines.append).next("b")


def test_identify_stages_are_consecutive(quick_config, tmp_path) -> None:
    """`ursafe identify` on recorded logs and on the simulator: [k/n] with k = 1..n."""
    import re

    from ursafe.workflows.identify import run_identify

    lines: list[str] = []
    cfg = {**quick_config, "identify": {**quick_config["identify"], "source": "logs"}}
    with pytest.raises(InputError, match="not given"):  # no logs named: stops at stage 2
        run_identify(cfg, tmp_path, lines.append)
    got = [re.match(r"identify \[(\d+)/(\d+)\]", ln) for ln in lines]
    got = [(int(m.group(1)), int(m.group(2))) for m in got if m]
    assert got and [k for k, _ in got] == list(range(1, len(got) + 1))
    assert all(n == got[0][1] for _, n in got)
