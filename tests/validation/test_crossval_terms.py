"""The cross-validation records and reports the friction terms each fold chose."""

from __future__ import annotations

from types import SimpleNamespace

from ursafe.validation.crossval import CrossValidation, Evaluation, Fold, _term_labels
from ursafe.validation.crossval.report import render


def test_fold_terms_from_the_model_and_in_the_report() -> None:
    joints = [{"joint": j + 1, "label": "load" if j == 2 else "transition only"} for j in range(6)]
    model = SimpleNamespace(extra={"friction_terms": {"joints": joints}})
    labels = _term_labels({"pc": model})
    assert labels[2] == "load" and labels[0] == "transition only"
    assert _term_labels({"pc": SimpleNamespace(extra={})}) == []
    ev = Evaluation("b", "held-out", 10, (0.0, 1.0), {"pc": [0.1] * 6, "published": [0.2] * 6},
                    {"pc": [0.5] * 6})  # fmt: skip
    fold = Fold("b", ["a", "c"], [ev], [], labels)
    cv = CrossValidation(["a", "b", "c"], [], ["pc"], "published", [1.0] * 6, [1.0] * 6, 0.8,
                         [fold])  # fmt: skip
    assert fold.to_dict()["friction_terms"] == labels
    text = render(cv)
    assert "## Friction terms chosen per fold" in text
    assert "- `b` held out: joint 1 transition only; joint 2 transition only; joint 3 load" in text
