"""The exact appropriate set (`realm-sim dataset appropriate`), `realm-sim evaluate --samples`, and the golden
test of the REACT metrics: the benchmark's own listener against our baselines."""

import json

import numpy as np
import pytest

from realm_sim import constants
from realm_sim.cli import main
from realm_sim.data import appropriate, synth
from realm_sim.data.datasets import open_dataset
from realm_sim.motion import FaceMotion, load_motion_npz, save_motion_npz

GOLDEN_CLIPS = 30  # test split: 4 clips of 8-10 s
BASELINES = ("mean_listener", "nearest_neighbour", "speaker_mirror")
SAMPLES = 10


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("react") / "bench"
    synth.generate_dataset(synth.SynthConfig(clips=GOLDEN_CLIPS, seed=0, duration_s=(8.0, 10.0)), root)
    return root


def run_cli(argv, capsys):
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def test_appropriate_set_layout_and_draws(bench, capsys):
    rc, out, _ = run_cli(["dataset", "appropriate", "--data", str(bench), "--split", "test", "--draws", "4"], capsys)
    assert rc == 0 and "4 draws of each of 4 clips" in out
    folder = bench / "appropriate" / "test"
    index = json.loads((folder / "appropriate.json").read_text())
    assert index["format"] == "realm-sim-appropriate" and index["draws"] == 4 and index["seed"] == 0
    ds = open_dataset(bench)  # the data set still opens; its splits are untouched
    assert ds.clip_ids("test") == list(index["clips"])
    close = constants.ARKIT_BLENDSHAPES.index("mouthClose")  # a constant of every listener
    blink = constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")
    for clip in ds.clips("test"):
        draws = [load_motion_npz(folder / clip.clip_id / name) for name in index["clips"][clip.clip_id]]
        assert [d.frames for d in draws] == [clip.frames] * 4 and all(d.fps == clip.fps for d in draws)
        assert all(np.allclose(d.expression[:, close], clip.listener_motion.expression[:, close]) for d in draws)
        assert not np.allclose(draws[0].expression[:, blink], draws[1].expression[:, blink])  # redrawn
        assert not np.allclose(draws[0].pose, clip.listener_motion.pose)
    # the same draws again from the Python side; another seed gives other draws
    again = appropriate.draw_listeners(bench, "test", 4)
    first = ds.clip_ids("test")[0]
    assert np.allclose(again[first][2].expression, load_motion_npz(folder / first / "draw_02.npz").expression,
                       atol=1e-6)
    other = appropriate.draw_listeners(bench, "test", 1, seed=1)
    assert not np.allclose(other[first][0].expression, again[first][0].expression)


def test_draws_follow_the_speakers_cues_as_the_generator_does(bench):
    """The cues read from truth.json are the generator's own: the draws equal `synth.redraw_listener`, which
    rebuilds the speaker's timeline (in a fresh espeak-ng process)."""
    config = synth.config_of(bench)
    speakers, listeners = synth.identities(config.seed)
    index, (clip_id, split, li) = next((i, p) for i, p in enumerate(synth.plan_splits(config)) if p[1] == "test")
    redrawn = synth.redraw_listener(config, index, synth.clip_speaker(config.seed, index, speakers, split),
                                    listeners[li], 2, seed=3)
    drawn = appropriate.draw_listeners(bench, "test", 2, seed=3)[clip_id]
    assert np.array_equal(redrawn, np.stack([d.expression for d in drawn]))


def test_every_listener_draws_the_benchmarks_listeners_for_the_clips_cues(bench):
    """`every_listener`: `draws` draws of each of the benchmark's listeners; the clip's own listener (at its
    own draw seed) is among them, and the others move otherwise (their rest smile differs)."""
    own = appropriate.draw_listeners(bench, "test", 2, seed=3)
    listeners = json.loads((bench / "dataset.json").read_text())["listeners"]
    ids = [entry["listener_id"] for entry in listeners]
    clip = open_dataset(bench).clips("test")[0]
    every = appropriate.draw_listeners(bench, "test", 2, seed=3, every_listener=True)[clip.clip_id]
    assert len(every) == 2 * len(ids) and all(m.frames == clip.frames for m in every)
    k = ids.index(clip.truth["listener_id"])
    again = appropriate.draw_listeners(bench, "test", 2, seed=3 + appropriate.MAX_DRAWS * (k + 1))[clip.clip_id]
    assert np.array_equal(every[2 * k].expression, again[0].expression)
    assert not np.array_equal(every[2 * k].expression, own[clip.clip_id][0].expression)
    smile = constants.ARKIT_BLENDSHAPES.index("mouthSmileLeft")
    assert len({round(float(np.median(m.expression[:, smile])), 2) for m in every}) > 1


def test_drawn_listeners_react_to_the_clips_cues(bench):
    """Every draw reacts to the clip's cues: the brow rises after emphasis cues more than at other frames."""
    column = constants.ARKIT_BLENDSHAPES.index("browInnerUp")
    truths = {c.clip_id: c.truth for c in open_dataset(bench).clips("train")}
    sets = appropriate.draw_listeners(bench, "train", 3, seed=5)
    after, elsewhere = [], []
    for clip_id, draws in sets.items():
        cues = [c["frame"] for c in truths[clip_id]["cues"] if c["type"] == "emphasis"]
        for d in draws:
            x = d.expression[:, column]
            after += [x[c + 8:c + 20].max() - x[c - 1] for c in cues if c + 20 < len(x)]
            elsewhere.append(np.median(np.abs(np.diff(x))) * 12)
    assert len(after) >= 20 and np.mean(after) > 5 * np.mean(elsewhere)


def test_appropriate_refuses_bad_input_on_one_line(bench, tmp_path, capsys):
    for argv, message in [(["--data", str(bench), "--split", "nope", "--draws", "2"], "no split 'nope'"),
                          (["--data", str(tmp_path), "--split", "test", "--draws", "2"], "not a synthetic benchmark")]:
        rc, _, err = run_cli(["dataset", "appropriate", *argv], capsys)
        assert rc == 2 and message in err and err.count("\n") == 1, err
    with pytest.raises(SystemExit) as usage:  # argparse's errors are one line too
        main(["dataset", "appropriate", "--data", str(bench), "--split", "test", "--draws", "0"])
    err = capsys.readouterr().err
    assert usage.value.code == 2 and "must be at least 1" in err and err.count("\n") == 1
    assert run_cli(["dataset", "appropriate", "--data", str(bench), "--split", "ood", "--draws", "2"], capsys)[0] == 0
    rc, _, err = run_cli(["dataset", "appropriate", "--data", str(bench), "--split", "ood", "--draws", "3"], capsys)
    assert rc == 2 and "--overwrite" in err
    ood = bench / "appropriate" / "ood"
    assert len(json.loads((ood / "appropriate.json").read_text())["clips"]["clip_0029"]) == 2  # untouched
    rc, _, _ = run_cli(["dataset", "appropriate", "--data", str(bench), "--split", "ood", "--draws", "3",
                        "--overwrite"], capsys)
    assert rc == 0 and len(list((ood / "clip_0029").glob("*.npz"))) == 3


def test_an_older_generator_is_refused(tmp_path, bench):
    import shutil
    copy = tmp_path / "old"
    shutil.copytree(bench / "test", copy / "test")
    meta = json.loads((bench / "dataset.json").read_text())
    meta["generator"]["version"] = 1
    (copy / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(Exception, match="generator version 1"):
        appropriate.draw_listeners(copy, "test", 2)


# --- evaluate --samples --------------------------------------------------------------------------

def write_samples(folder, split, per_clip: dict[str, list[FaceMotion]]):
    """Sample s of every clip to folder/sample_<s>/<split>/<clip>.npz, as `realm-sim generate` lays it out."""
    dirs = []
    for s in range(len(next(iter(per_clip.values())))):
        d = folder / f"sample_{s:02d}"
        for clip_id, motions in per_clip.items():
            save_motion_npz(d / split / f"{clip_id}.npz", motions[s])
        dirs.append(str(d))
    return dirs


def baseline_samples(ds, name):
    """SAMPLES runs of a baseline on the test split, seeded as `realm-sim generate --seed 1000*s` would."""
    from policies import make_policy

    policy = make_policy(name)
    policy.fit(ds)
    out = {}
    for i, clip in enumerate(ds.clips("test")):
        first = FaceMotion(clip.listener_motion.expression[:1], clip.listener_motion.pose[:1], clip.fps)
        extra = {"speaker_motion": clip.speaker_motion} if policy.needs_speaker_motion else {}
        out[clip.clip_id] = [policy.generate(clip.speaker_features, clip.fps, history=first, seed=1000 * s + i,
                                             **extra) for s in range(SAMPLES)]
    return policy, out


@pytest.fixture(scope="module")
def golden(bench, tmp_path_factory):
    """Every method's evaluate --samples report against a 10-draw appropriate set of the test split."""
    work = tmp_path_factory.mktemp("golden")
    folder = appropriate.folder_of(bench, "test")
    appropriate.write_appropriate(bench, "test", SAMPLES, seed=0, overwrite=folder.exists())
    own = appropriate.write_appropriate(bench, "test", SAMPLES, seed=1, as_samples=work / "listener")
    methods = {"listener": sorted(str(d) for d in own.iterdir() if d.is_dir())}
    policies, ds = {}, open_dataset(bench)
    for name in BASELINES:
        policies[name], per_clip = baseline_samples(ds, name)
        methods[name] = write_samples(work / name, "test", per_clip)
    reports = {}
    for name, dirs in methods.items():
        out = work / f"{name}.json"
        assert main(["evaluate", "--data", str(bench), "--split", "test", "--pred", dirs[0], "--samples", *dirs,
                     "--out", str(out)]) == 0
        reports[name] = json.loads(out.read_text())
    return reports, policies


def test_the_benchmarks_own_listener_scores_best_on_frcorr_and_near_best_on_frdist(golden, capsys):
    reports, _ = golden
    react = {name: r["react"] for name, r in reports.items()}
    table = {name: {f"{k} {b}": react[name][b][k] for b in ("expression", "pose") for k in ("frcorr", "frdist")}
             for name in react}
    print(json.dumps(table, indent=1))  # the figures docs/evaluation.md quotes (pytest -s shows them)
    for block in ("expression", "pose"):
        own = react["listener"][block]
        for name in BASELINES:
            assert own["frcorr"] > react[name][block]["frcorr"] + 0.05, (block, name)
        best = min(react[name][block]["frdist"] for name in BASELINES)
        assert own["frdist"] <= 1.1 * best, block  # near the best (a constant at the mean is near in DTW)
        for name in ("nearest_neighbour", "speaker_mirror"):  # methods that output real motion
            assert own["frdist"] < react[name][block]["frdist"], (block, name)
    assert react["listener"]["pose"]["frdist"] <= min(react[n]["pose"]["frdist"] for n in BASELINES)
    # the held-out draws are as diverse as the appropriate set itself
    for block in ("expression", "pose"):
        own = react["listener"][block]
        assert own["frdiv"] == pytest.approx(own["frdiv_gt"], rel=0.25)
        assert own["frvar"] == pytest.approx(own["frvar_gt"], rel=0.25)


def test_deterministic_methods_score_zero_on_frdiv(golden):
    reports, policies = golden
    for name in BASELINES:
        for block in ("expression", "pose"):
            assert reports[name]["react"][block]["frdiv"] == 0.0, (name, block)
        assert reports[name]["react"]["samples_per_clip"] == [SAMPLES]
    assert reports["listener"]["react"]["expression"]["frdiv"] > 0.0
    # the speaker mirror is the speaker delayed by d frames: its synchrony lag is exactly d
    delay = int(policies["speaker_mirror"].state["delay_frames"])
    assert reports["speaker_mirror"]["react"]["pose"]["frsyn"] == delay
    assert reports["speaker_mirror"]["react"]["pose"]["frsyn_signed_lag"] == delay
    # a constant prediction has no synchrony: every sample is left out
    assert reports["mean_listener"]["react"]["pose"]["frsyn"] is None
    assert reports["mean_listener"]["react"]["pose"]["frsyn_skipped"] == SAMPLES * 4
    assert reports["mean_listener"]["react"]["expression"]["frcorr"] == 0.0


def test_evaluate_samples_errors(bench, tmp_path, capsys):
    ds = open_dataset(bench)
    gt = {c.clip_id: [c.listener_motion] * 2 for c in ds.clips("train")}
    dirs = write_samples(tmp_path / "s", "train", gt)
    out = tmp_path / "r.json"
    base = ["evaluate", "--data", str(bench), "--split", "train", "--pred", dirs[0], "--out", str(out)]
    rc, _, err = run_cli(base + ["--samples", *dirs], capsys)
    assert rc == 2 and "no appropriate set" in err and "realm-sim dataset appropriate" in err
    assert err.count("\n") == 1 and not out.exists()
    rc, _, err = run_cli(base + ["--samples", dirs[0]], capsys)
    assert rc == 2 and "at least 2 samples" in err
    save_motion_npz(tmp_path / "s" / "sample_01" / "train" / "clip_0000.npz",
                    FaceMotion(np.zeros((5, 52)), np.zeros((5, 3)), 30.0))
    assert main(["dataset", "appropriate", "--data", str(bench), "--split", "train", "--draws", "2"]) == 0
    rc, out_text, err = run_cli(base + ["--samples", *dirs], capsys)
    assert rc == 2 and "sample does not match the ground truth" in err and "5 frames" in err
    rc, _, err = run_cli(["evaluate", "--pred", dirs[0], "--gt", dirs[1], "--samples", *dirs, "--out", str(out)],
                         capsys)
    assert rc == 2 and "go with --data" in err
