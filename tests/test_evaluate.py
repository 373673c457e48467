"""`realm-sim evaluate`: folder and data-set modes, the printed table, the JSON report, mismatch errors."""

import json

import numpy as np
import pytest

from realm_sim import constants, evaluation
from realm_sim.cli import main
from realm_sim.motion import FaceMotion, load_motion_npz, save_motion_npz

FPS = 30.0


def blinking_motion(frames, rng, blink_starts, gate=False):
    x = rng.random((frames, 52)) * 0.2
    for s in blink_starts:  # 9 frames closed between open frames: crossings at s - 0.5, s + 8.5 = 300 ms
        for name in ("eyeBlinkLeft", "eyeBlinkRight"):
            j = constants.ARKIT_BLENDSHAPES.index(name)
            x[s - 1:s + 10, j] = 0.0
            x[s:s + 9, j] = 1.0
    r = np.cumsum(rng.normal(scale=0.01, size=(frames, 3)), axis=0)
    return FaceMotion(x, r, FPS, gate=rng.random(frames) if gate else None)


@pytest.fixture
def folders(tmp_path):
    rng = np.random.default_rng(0)
    for d in ("pred", "gt", "speaker"):
        (tmp_path / d).mkdir()
    for i, frames in enumerate((120, 90)):
        save_motion_npz(tmp_path / "gt" / f"clip{i}.npz", blinking_motion(frames, rng, [10, 60]))
        save_motion_npz(tmp_path / "pred" / f"clip{i}.npz", blinking_motion(frames, rng, [30], gate=True))
        save_motion_npz(tmp_path / "speaker" / f"clip{i}.npz", blinking_motion(frames, rng, []))
    return tmp_path


def test_folder_mode_writes_report_and_prints_table(folders, capsys):
    out = folders / "report.json"
    rc = main(["evaluate", "--pred", str(folders / "pred"), "--gt", str(folders / "gt"),
               "--speaker", str(folders / "speaker"), "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "L1 exp" in printed and "ground truth" in printed and "×100" in printed
    report = json.loads(out.read_text())
    assert report["clips"] == 2 and report["frames"] == 210
    for block in ("expression", "pose"):
        m = report["metrics"][block]
        for key in ("l1", "fd", "fid_fm", "fid_delta_fm", "rpcc", "var", "var_gt", "var_abs_error"):
            assert np.isfinite(m[key]), key
    # blinks: GT has 4 blinks of 300 ms in 7 s, the prediction 2
    assert report["blinks"]["gt"]["blinks"] == 4 and report["blinks"]["pred"]["blinks"] == 2
    assert report["blinks"]["rate_error_bpm"] == pytest.approx(60 * 2 / 7.0)
    assert report["blinks"]["gt"]["duration_ms"] == pytest.approx(300.0, abs=1e-6)
    gate = report["gate"]["expression"]
    assert gate["onset_alignment"]["onsets"] > 0 and "chance_mean_abs_offset_frames" in gate["onset_alignment"]


def test_identical_folders_score_zero(folders, tmp_path):
    report = evaluation.evaluate(evaluation.pair_folders(folders / "gt", folders / "gt"))
    assert report["metrics"]["expression"]["l1"] == 0.0
    assert all(0.0 <= report["metrics"][b][m] < 1e-8 for b in ("expression", "pose")
               for m in ("fd", "fid_fm", "fid_delta_fm"))  # never the root's -1e-10 rounding
    assert "rpcc" not in report["metrics"]["pose"] and report["gate"] is None


def test_mismatched_folders_list_every_problem(folders, capsys):
    rng = np.random.default_rng(1)
    (folders / "pred" / "clip1.npz").unlink()
    save_motion_npz(folders / "pred" / "clip0.npz", blinking_motion(100, rng, []))
    save_motion_npz(folders / "pred" / "extra.npz", blinking_motion(100, rng, []))
    rc = main(["evaluate", "--pred", str(folders / "pred"), "--gt", str(folders / "gt"),
               "--out", str(folders / "r.json")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "clip0.npz: 100 frames, ground truth 120" in err
    assert "clip1.npz: missing" in err and "extra.npz: no ground truth" in err
    assert not (folders / "r.json").exists()


def test_dimension_mismatch_and_existing_output_refused(folders, capsys):
    bad = FaceMotion(np.zeros((120, 10)), np.zeros((120, 3)), FPS, names=tuple(f"e{i}" for i in range(10)))
    save_motion_npz(folders / "pred" / "clip0.npz", bad)
    rc = main(["evaluate", "--pred", str(folders / "pred"), "--gt", str(folders / "gt"), "--out",
               str(folders / "r.json")])
    assert rc == 2 and "expression has 10 dimensions, ground truth 52" in capsys.readouterr().err
    truth = load_motion_npz(folders / "gt" / "clip0.npz")
    save_motion_npz(folders / "pred" / "clip0.npz", FaceMotion(truth.expression, truth.pose, 24.0))
    rc = main(["evaluate", "--pred", str(folders / "pred"), "--gt", str(folders / "gt"), "--out",
               str(folders / "r.json")])
    assert rc == 2 and "clip0.npz: 24 fps, ground truth 30" in capsys.readouterr().err
    (folders / "keep.json").write_text("{}")
    rc = main(["evaluate", "--pred", str(folders / "gt"), "--gt", str(folders / "gt"), "--out",
               str(folders / "keep.json")])
    assert rc == 2 and "exists" in capsys.readouterr().err
    assert (folders / "keep.json").read_text() == "{}"
    before = (folders / "gt" / "clip1.npz").read_bytes()
    rc = main(["evaluate", "--pred", str(folders / "gt"), "--gt", str(folders / "gt"), "--out",
               str(folders / "gt" / "clip1.npz"), "--overwrite"])  # --overwrite never replaces an input
    assert rc == 2 and "is one of this command's inputs" in capsys.readouterr().err
    assert (folders / "gt" / "clip1.npz").read_bytes() == before
    assert main(["evaluate", "--pred", str(folders / "gt"), "--out", str(folders / "x.json")]) == 2


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "data"
    assert main(["dataset", "synth", "--out", str(root), "--clips", "6", "--seed", "3", "--duration-s", "4", "5"]) == 0
    return root


@pytest.mark.parametrize("policy", ["speaker_mirror", "mean_listener"])
def test_dataset_mode_through_the_batch_generate_path(synth, tmp_path, policy, capsys):
    pred = tmp_path / "pred"
    assert main(["generate", "--data", str(synth), "--split", "test", "--policy", policy, "--out", str(pred)]) == 0
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--data", str(synth), "--split", "test", "--pred", str(pred), "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["inputs"]["split"] == "test" and report["clips"] >= 1
    m = report["metrics"]
    assert all(np.isfinite(m[b][k]) for b in ("expression", "pose") for k in ("l1", "fd", "rpcc", "var_gt"))
    assert report["blinks"]["gt"]["blinks"] >= 0 and report["gate"] is None
    assert "L1 exp" in capsys.readouterr().out
    # the same folder without its split level, and a wrong split
    assert main(["evaluate", "--data", str(synth), "--split", "test", "--pred", str(pred / "test"),
                 "--out", str(tmp_path / "b.json")]) == 0
    assert main(["evaluate", "--data", str(synth), "--split", "ood", "--pred", str(pred / "test"),
                 "--out", str(tmp_path / "c.json")]) == 2
