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
    key_text = key_path.read_text()
    for target in (key_path, sheet):  # --overwrite replaces an old result, never the key or a sheet
        assert main(["study", "analyze", str(sheet), "--key", str(key_path), "--json", str(target), "--overwrite"]) == 2
    assert key_path.read_text() == key_text


def test_raters_who_fail_an_attention_check_are_left_out(tmp_path):
    key = _key(["realm", "baseline"], clips=4)
    key["clips"]["clip04"]["attention"] = 2
    rows = _synthetic_ratings(key, {"realm": 4.0, "baseline": 2.0}, raters=6)
    rows = [r[:3] + [2, 2, 2, 2] if r[1] == "clip04" else r for r in rows]  # everyone obeys the check ...
    rows = [r[:3] + [5, 5, 5, 5] if r[1] == "clip04" and r[0] == "rater03" else r for r in rows]  # ... but one
    sheet = tmp_path / "ratings.csv"
    _write_sheet(sheet, rows)
    result = study.analyze(study.read_ratings([sheet], key))
    assert result.excluded_raters == ("rater03",) and result.raters == 5
    assert result.ratings == 5 * 3 * 2  # attention-check ratings never count
    assert "failed or skipped an attention check: rater03" in study.format_report(result)
    _write_sheet(sheet, [r for r in rows if not (r[1] == "clip04" and r[0] == "rater05")])  # a check not taken
    result = study.analyze(study.read_ratings([sheet], key), study.attention_clips(key))
    assert study.attention_clips(key) == ("clip04",) and result.excluded_raters == ("rater03", "rater05")
    key["clips"]["clip04"]["attention"] = "x"
    (tmp_path / "key.json").write_text(json.dumps(key))
    with pytest.raises(InputError, match="clip 'clip04': 'attention' must be the score 1-5"):
        study.load_key(tmp_path / "key.json")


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


# --- study make ---------------------------------------------------------------------------------

from realm_sim import constants  # noqa: E402
from realm_sim.audio import save_wav  # noqa: E402
from realm_sim.demo import read_video, render_panels, video_streams  # noqa: E402
from realm_sim.motion import neutral_motion, save_motion_npz  # noqa: E402

FRAMES, NEUTRAL, PANEL = 48, 30, (64, 64)
# Neutral for the calibration second, then a smooth 8-frame rise to the pose, held.
_RAMP = np.clip((np.arange(FRAMES) - NEUTRAL) / 8.0, 0.0, 1.0)
RISE = _RAMP ** 2 * (3 - 2 * _RAMP)  # smoothstep


def _pose(kind):
    """Three clearly different faces: jaw open, eyes shut, head turned."""
    m = neutral_motion(FRAMES)
    if kind == "jaw":
        m.expression[:, constants.ARKIT_BLENDSHAPES.index("jawOpen")] = RISE
    elif kind == "blink":
        for name in ("eyeBlinkLeft", "eyeBlinkRight"):
            m.expression[:, constants.ARKIT_BLENDSHAPES.index(name)] = RISE
    else:
        m.pose[:, 1] = 0.4 * RISE
    return m


@pytest.fixture
def study_inputs(tmp_path):
    """A two-clip robot-preset data set and three methods' batch outputs."""
    root = tmp_path / "data"
    clips = ["c0", "c1"]
    (root).mkdir()
    (root / "dataset.json").write_text(json.dumps({"name": "tiny", "fps": 30.0, "preset": "robot",
                                                   "splits": {"test": clips}}))
    t = np.arange(int(16000 * FRAMES / 30)) / 16000
    for clip in clips:
        folder = root / "test" / clip
        folder.mkdir(parents=True)
        save_wav(folder / "speaker.wav", 0.2 * np.sin(2 * np.pi * 200 * t), 16000)
        save_motion_npz(folder / "speaker.npz", neutral_motion(FRAMES))
        save_motion_npz(folder / "listener.npz", neutral_motion(FRAMES))
    methods = {}
    for kind in ("jaw", "blink", "yaw"):
        for clip in clips:
            save_motion_npz(tmp_path / kind / "test" / f"{clip}.npz", _pose(kind))
        methods[kind] = tmp_path / kind
    return root, methods


def test_made_videos_match_the_key(tmp_path, study_inputs):
    root, methods = study_inputs
    out = tmp_path / "study"
    args = ["study", "make", "--data", str(root), "--split", "test", "--clips", "2", "--out", str(out),
            "--size", f"{PANEL[0]}x{PANEL[1]}", "--seed", "3", "--attention-checks", "1",
            "--methods"] + [f"{k}={v}" for k, v in methods.items()]
    assert main(args) == 0
    key_path = tmp_path / "study.key.json"
    assert key_path.is_file() and not list(out.rglob("*key*"))  # the key is kept apart
    key = study.load_key(key_path)
    assert sorted(key["clips"]) == ["clip01", "clip02", "clip03"]
    checks = [c for c, e in key["clips"].items() if "attention" in e]
    assert len(checks) == 1 and key["clips"][checks[0]]["attention"] in (1, 2, 4, 5)
    assert sorted(e["source"] for c, e in key["clips"].items() if c not in checks) == ["c0", "c1"]
    with open(out / study.SHEET_FILE) as f:
        sheet = list(csv.DictReader(f))
    assert [(r["clip"], r["panel"]) for r in sheet] == [(c, p) for c in key["clips"] for p in "ABC"]
    assert "naturalness" in (out / study.INSTRUCTIONS_FILE).read_text()

    # Reference render of each method alone; every panel of every study video is closest to its key method.
    reference = {}
    for kind, folder in methods.items():
        render_panels([_pose(kind)], ["A"], tmp_path / f"ref_{kind}.mp4", size=PANEL)
        reference[kind] = read_video(tmp_path / f"ref_{kind}.mp4")[1][-1].astype(float)
    top = next(iter(reference.values())).shape[0]  # label bar + panel
    faces = {k: r[top - PANEL[1]:top] for k, r in reference.items()}
    for clip, entry in key["clips"].items():
        video = out / entry["video"]
        _, frames = read_video(video)
        assert frames.shape[0] == FRAMES and frames.shape[2] == 3 * PANEL[0]
        assert sum("Audio:" in s for s in video_streams(video)) == 1
        last = frames[-1].astype(float)
        for i, (panel, method) in enumerate(entry["panels"].items()):
            crop = last[top - PANEL[1]:top, i * PANEL[0]:(i + 1) * PANEL[0]]
            errors = {k: np.abs(crop - face).mean() for k, face in faces.items()}
            assert min(errors, key=errors.get) == method, (clip, panel, errors)
        if clip in checks:  # the caption bar under the panels is blank first, written from the middle on
            assert frames.shape[1] > top
            assert frames[0, top:].max() < 60 < frames[-1, top:].max()
        else:
            assert frames.shape[1] == top

    # A filled-in sheet analyses; re-making over the folder is refused without --overwrite.
    assert main(args) == 2


def test_make_refuses_bad_input(tmp_path, study_inputs):
    root, methods = study_inputs
    base = ["study", "make", "--data", str(root), "--split", "test", "--out", str(tmp_path / "s"), "--size", "64x64"]
    with pytest.raises(InputError, match="only 2 clip"):
        study.make_study(root, "test", methods, clips=5, out=tmp_path / "s")
    with pytest.raises(InputError, match="kept apart"):
        study.make_study(root, "test", methods, clips=1, out=tmp_path / "s", key_path=tmp_path / "s" / "key.json")
    with pytest.raises(InputError, match="no split 'val'"):
        study.make_study(root, "val", methods, clips=1, out=tmp_path / "s")
    assert main(base + ["--clips", "1", "--methods", str(tmp_path / "nowhere"), "--truth"]) == 2
    assert not (tmp_path / "s").exists() and not (tmp_path / "s.key.json").exists()
