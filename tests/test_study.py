"""The blinded study kit: analysis recovers a better method, bad sheets fail on one line, made videos match the key."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from realm_sim import study
from realm_sim.cli import main
from realm_sim.errors import InputError


def _key(methods, clips, seed=0):
    panels = study.assign_panels(list(methods), [f"clip{i + 1:02d}" for i in range(clips)], np.random.default_rng(seed))
    return {"format": study.KEY_FORMAT, "clips": {c: {"panels": p} for c, p in panels.items()}}


def _write_sheet(path, rows):
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(study.SHEET_COLUMNS)
        writer.writerows(rows)


def _synthetic_ratings(key, means, raters=25, seed=1):
    """Every rater scores every panel: round(mean of the method + noise), clipped to 1-5."""
    rng = np.random.default_rng(seed)
    rows = []
    for r in range(raters):
        for clip, entry in key["clips"].items():
            for panel, method in entry["panels"].items():
                scores = np.clip(np.round(means[method] + rng.normal(0, 0.8, 4)), 1, 5).astype(int)
                rows.append([f"rater{r:02d}", clip, panel, *scores])
    return rows


def test_panel_labels_and_assignment_are_random_permutations():
    assert study.panel_labels(3) == ["A", "B", "C"]
    assert study.panel_labels(28)[-2:] == ["AA", "AB"]
    methods = ["realm", "baseline", "truth"]
    panels = study.assign_panels(methods, [f"c{i}" for i in range(30)], np.random.default_rng(0))
    orders = {tuple(p.values()) for p in panels.values()}
    assert all(sorted(p.values()) == sorted(methods) and list(p) == ["A", "B", "C"] for p in panels.values())
    assert len(orders) > 1  # the order changes from clip to clip


def test_analysis_recovers_the_better_method(tmp_path):
    key = _key(["realm", "listenformer", "rlhg"], clips=5)
    key_path = tmp_path / "study.key.json"
    key_path.write_text(json.dumps(key))
    sheet = tmp_path / "ratings.csv"
    _write_sheet(sheet, _synthetic_ratings(key, {"realm": 4.2, "listenformer": 3.4, "rlhg": 2.3}))
    result = study.analyze(study.read_ratings([sheet], study.load_key(key_path)))
    assert result.raters == 25 and result.ratings == 25 * 5 * 3
    for criterion in study.CRITERIA:
        assert result.mos["realm"][criterion] > result.mos["listenformer"][criterion] > result.mos["rlhg"][criterion]
    assert {c.best for c in result.comparisons} == {"realm"}
    assert len(result.comparisons) == 2 * len(study.CRITERIA)
    for c in result.comparisons:
        assert c.pairs == 125 and c.mean_difference > 0 and c.p_value < 0.01

    out = tmp_path / "results.json"
    assert main(["study", "analyze", str(sheet), "--key", str(key_path), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["mos"]["realm"]["preference"] == pytest.approx(result.mos["realm"]["preference"])


def test_equal_methods_are_not_significant(tmp_path):
    key = _key(["a", "b"], clips=5)
    sheet = tmp_path / "ratings.csv"
    _write_sheet(sheet, _synthetic_ratings(key, {"a": 3.0, "b": 3.0}, raters=10))
    result = study.analyze(study.read_ratings([sheet], key))
    assert all(c.p_value > 0.01 for c in result.comparisons)


@pytest.mark.parametrize("row, message", [
    (["r1", "clip01", "A", 4, 9, 3, 3], "row 2, column 'synchrony': score 9 is outside 1-5"),
    (["r1", "clip01", "A", 0, 3, 3, 3], "row 2, column 'naturalness': score 0 is outside 1-5"),
    (["r1", "clip01", "A", 4, 3, "good", 3], "row 2, column 'appropriateness': 'good' is not a whole number"),
    (["r1", "clip01", "A", 4, 3, 3, ""], "row 2, column 'preference': '' is not a whole number"),
    (["r1", "clip99", "A", 4, 3, 3, 3], "row 2, column 'clip': unknown clip 'clip99'"),
    (["r1", "clip01", "Q", 4, 3, 3, 3], "row 2, column 'panel': clip 'clip01' has no panel 'Q'"),
    (["", "clip01", "A", 4, 3, 3, 3], "row 2, column 'rater': empty"),
])
def test_bad_ratings_name_row_and_column(tmp_path, row, message):
    key = _key(["a", "b"], clips=2)
    sheet = tmp_path / "ratings.csv"
    _write_sheet(sheet, [row])
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        study.read_ratings([sheet], key)


def test_duplicate_rating_and_missing_column_and_cli_exit_code(tmp_path, capsys):
    key = _key(["a", "b"], clips=2)
    key_path = tmp_path / "k.json"
    key_path.write_text(json.dumps(key))
    sheet = tmp_path / "ratings.csv"
    _write_sheet(sheet, [["r1", "clip01", "A", 4, 3, 3, 3], ["r1", "clip01", "A", 2, 3, 3, 3]])
    with pytest.raises(InputError, match="row 3, column 'panel': rater 'r1' already rated clip 'clip01' panel 'A'"):
        study.read_ratings([sheet], key)
    sheet.write_text("rater,clip,panel,naturalness\nr1,clip01,A,4\n")
    with pytest.raises(InputError, match="row 1: missing column 'synchrony'"):
        study.read_ratings([sheet], key)
    _write_sheet(sheet, [["r1", "clip01", "A", 4, 6, 3, 3]])
    assert main(["study", "analyze", str(sheet), "--key", str(key_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "row 2, column 'synchrony'" in err[0]
    (tmp_path / "bad.json").write_text("{}")
    assert main(["study", "analyze", str(sheet), "--key", str(tmp_path / "bad.json")]) == 2
