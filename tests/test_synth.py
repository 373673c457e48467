"""Synthetic benchmark: determinism, robot-side ranges, and the truth recovered from the signals alone.

The speech speaker (espeak-ng) is the default; the buzz speaker of generator version 1 is checked too.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from realm_sim import audio, cli, constants, detectors
from realm_sim.data import synth
from realm_sim.motion import load_motion_npz


def _generate(out: Path, **kw) -> dict:
    cfg = synth.SynthConfig(**{"clips": 3, "seed": 0, "duration_s": (8.0, 10.0), **kw})
    return synth.generate_dataset(cfg, out)


def _files(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("speaker", ["speech", "buzz"])
def test_same_seed_gives_identical_bytes_and_other_seeds_differ(tmp_path, speaker):
    _generate(tmp_path / "a", seed=7, speaker=speaker)
    synth.generate_dataset(synth.SynthConfig(clips=3, seed=7, duration_s=(8.0, 10.0), speaker=speaker),
                           tmp_path / "b", workers=1)  # the bytes do not depend on the workers
    _generate(tmp_path / "c", seed=8, speaker=speaker)
    a, b, c = _files(tmp_path / "a"), _files(tmp_path / "b"), _files(tmp_path / "c")
    assert len(a) == 3 * 4 + 1 and a == b
    differing = [k for k in a if k in c and a[k] != c[k]]
    assert any(k.endswith("speaker.wav") for k in differing)
    assert any(k.endswith("listener.npz") for k in differing)
    if speaker == "speech":  # other seeds: other voices and other words
        meta_a, meta_c = (json.loads((tmp_path / x / "dataset.json").read_text()) for x in "ac")
        voices = lambda m: [(s["language"], s["variant"], s["rate_wpm"]) for s in m["speakers"]]  # noqa: E731
        assert voices(meta_a) != voices(meta_c)
        texts = lambda root: {p["text"] for t in root.glob("*/*/truth.json")  # noqa: E731
                              for p in json.loads(t.read_text())["phrases"]}
        assert texts(tmp_path / "a") and not texts(tmp_path / "a") & texts(tmp_path / "c")


def test_speech_speakers_voices_accents_and_held_out_ood_speakers(tmp_path):
    speakers, _ = synth.identities(0)
    voices = {(s.language, s.variant) for s in speakers}
    assert len(voices) == len(speakers) >= 8
    assert {s.gender for s in speakers} == {"female", "male"} and len({s.language for s in speakers}) >= 5
    held_out = [s for s in speakers if s.held_out]
    assert {s.gender for s in held_out} == {"female", "male"}
    meta = _generate(tmp_path / "s", clips=20)
    spk = {name: set(split["speakers"]) for name, split in meta["summary"]["splits"].items()}
    assert spk["ood"] <= {s.speaker_id for s in held_out}
    assert not (spk["train"] | spk["test"]) & {s.speaker_id for s in held_out}


@pytest.mark.parametrize("speaker", ["speech", "buzz"])
def test_layout_ranges_identities_and_summary(tmp_path, speaker):
    meta = _generate(tmp_path / "d", clips=7, speaker=speaker)
    root = tmp_path / "d"
    on_disk = json.loads((root / "dataset.json").read_text())
    assert on_disk["summary"] == meta["summary"] and on_disk["preset"] == "robot" and on_disk["fps"] == 30.0
    assert {s: len(v) for s, v in on_disk["splits"].items()} == {"train": 5, "test": 1, "ood": 1}
    ids = {s: {json.loads((root / s / c / "truth.json").read_text())["listener_id"] for c in clips}
           for s, clips in on_disk["splits"].items()}
    assert ids["test"] <= ids["train"] and not (ids["ood"] & ids["train"])
    for split, clips in on_disk["splits"].items():
        for clip in clips:
            folder = root / split / clip
            samples, sr = audio.load_wav(folder / "speaker.wav")
            assert sr == 16000
            for name in ("speaker.npz", "listener.npz"):
                m = load_motion_npz(folder / name)
                assert m.is_robot_preset and m.fps == 30.0
                assert audio.frames_for_samples(len(samples), sr, m.fps) == m.frames
                assert m.blendshapes.min() >= 0.0 and m.blendshapes.max() <= 1.0
                for axis, (lo, hi) in enumerate(synth.HEAD_LIMITS_RAD):
                    assert lo <= m.head[:, axis].min() and m.head[:, axis].max() <= hi
            lst = load_motion_npz(folder / "listener.npz")
            assert lst.blendshapes[:, constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")].max() > 0.85


def test_speech_truth_agrees_with_the_signals_on_40_clips(tmp_path):
    """The issue's bar: pause onsets in the WAV, emphasis inside its word, reactions at the stated lag."""
    root = tmp_path / "forty"
    synth.generate_dataset(synth.SynthConfig(clips=40, seed=5, duration_s=(12.0, 16.0)), root)
    a = synth.truth_agreement(root)
    assert a["clips"] == 40 and a["pause_onsets"]["cues"] >= 80 and a["emphasis"]["words"] >= 20
    assert a["pause_onsets"]["recovered"] >= 0.95
    assert a["emphasis"]["inside_word"] == 1.0
    for kind, r in a["reactions"].items():
        assert r["answered_cues"] >= 5 and r["onset_at_lag"] >= 0.95, kind
    truths = [json.loads(p.read_text()) for p in root.glob("*/*/truth.json")]
    assert {t["background"] for t in truths} == set(synth.BEDS)  # silence and every kind of noise


def test_silence_stretches_are_silent_and_the_listener_idles_in_them(tmp_path):
    root = tmp_path / "quiet"
    synth.generate_dataset(synth.SynthConfig(clips=6, seed=2, duration_s=(40.0, 45.0)), root)
    stretches = 0
    for truth_path in root.glob("*/*/truth.json"):
        truth = json.loads(truth_path.read_text())
        samples, sr = audio.load_wav(truth_path.parent / "speaker.wav")
        sounding = detectors.sounding_frames(samples, sr, truth["fps"], truth["frames"])
        for s in truth["stretches"]:
            a, b = int(np.ceil(s["start_s"] * truth["fps"])) + 2, int(s["end_s"] * truth["fps"]) - 1
            assert b - a >= 2 * truth["fps"] and not sounding[a:b].any()
            assert not [c for c in truth["cues"] if a <= c["frame"] < b]
            assert not [r for r in truth["reactions"] if a + truth["lag_frames"] + 2 <= r["frame"] < b]
            stretches += 1
    assert stretches >= 2


@pytest.mark.parametrize("lag", [4, 8, 12])
def test_reactions_follow_cues_detected_in_the_wav_by_the_lag(tmp_path, lag):
    """Cue onsets from the WAV's energy and pitch; reaction onsets from the listener's head velocity; no truth.json."""
    root = tmp_path / f"lag{lag}"
    synth.generate_dataset(synth.SynthConfig(clips=3, seed=11, lag_frames=lag, duration_s=(45.0, 50.0),
                                             speaker="buzz"), root)
    offsets = []
    for listener_npz in sorted(root.glob("*/*/listener.npz")):
        motion = load_motion_npz(listener_npz)
        samples, sr = audio.load_wav(listener_npz.parent / "speaker.wav")
        cues = detectors.speech_cues(samples, sr, motion.fps, motion.frames)
        assert len(cues["pause_onset"]) and len(cues["emphasis"])
        onsets = detectors.reaction_onsets(motion.head)
        for cue in np.union1d(cues["pause_onset"], cues["emphasis"]):
            following = onsets[(onsets >= cue) & (onsets <= cue + motion.fps)]  # first onset within 1 s
            if len(following):
                offsets.append(int(following[0] - cue))
    assert len(offsets) >= 30
    assert abs(np.median(offsets) - lag) <= 1.0


def test_blink_rate_and_duration_from_the_shared_detector_match_the_sidecar(tmp_path):
    root = tmp_path / "blinks"
    synth.generate_dataset(synth.SynthConfig(clips=4, seed=3, duration_s=(50.0, 60.0)), root)
    openness, truth_blinks, seconds = [], [], 0.0
    for listener_npz in sorted(root.glob("*/*/listener.npz")):
        openness.append(detectors.eye_openness_from_blendshapes(load_motion_npz(listener_npz).blendshapes))
        truth = json.loads((listener_npz.parent / "truth.json").read_text())
        truth_blinks += truth["blinks"]
        seconds += truth["duration_s"]
    measured = detectors.blink_statistics(openness, 30.0)
    truth_rate = 60.0 * len(truth_blinks) / seconds
    truth_ms = 1000.0 * np.mean([b["duration_s"] for b in truth_blinks])
    assert 12.0 <= truth_rate <= 24.0 and 240.0 <= truth_ms <= 340.0  # human-like
    assert abs(measured["rate_bpm"] - truth_rate) <= 0.05 * truth_rate
    assert abs(measured["duration_ms"] - truth_ms) <= 0.05 * truth_ms


def test_cli_synth_prints_summary_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "cli"
    assert cli.main(["dataset", "synth", "--out", str(out), "--clips", "3", "--seed", "1",
                     "--duration-s", "6", "8", "--lag-frames", "4"]) == 0
    printed = capsys.readouterr().out
    assert "clips 3" in printed and "blinks" in printed and "lag 4 frames" in printed
    assert cli.main(["dataset", "synth", "--out", str(out), "--clips", "3"]) == 2  # exists, not empty
    assert "not empty" in capsys.readouterr().err
    assert cli.main(["dataset", "synth", "--out", str(tmp_path / "x"), "--clips", "2"]) == 2
    assert "--clips" in capsys.readouterr().err
    for option, message in ((["--duration-s", "4", "inf"], "--duration-s must be MIN MAX with 4 <= MIN <= MAX <= 3600"),
                            (["--duration-s", "4", "1e6"], "--duration-s must be"),
                            (["--fps", "1e9"], "--fps must be between 10 and 240"),
                            (["--fps", "1e-3"], "--fps must be between"),
                            (["--clips", "1000000000"],
                             "--clips must be 3 (one per split: train, test, ood) to 100000")):
        assert cli.main(["dataset", "synth", "--out", str(tmp_path / "x"),
                         *(["--clips", "3"] if "--clips" not in option else []), *option]) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:  # argparse's errors are one line too
        cli.main(["dataset", "synth", "--out", str(tmp_path / "x"), "--seed", "-1"])
    err = capsys.readouterr().err
    assert usage.value.code == 2 and err.count("\n") == 1 and "argument --seed: must be at least 0" in err
    assert not (tmp_path / "x").exists()
    assert cli.main(["dataset", "info", str(out)]) == 0
    assert '"layout": "synthetic"' in capsys.readouterr().out


def test_redraw_listener_keeps_the_speaker_and_draws_the_listener_anew(tmp_path):
    cfg = synth.SynthConfig(clips=3, seed=0, duration_s=(8.0, 10.0))
    synth.generate_dataset(cfg, tmp_path / "d")
    speakers, listeners = synth.identities(cfg.seed)
    index, (clip_id, split, li) = 1, synth.plan_splits(cfg)[1]
    truth = load_motion_npz(tmp_path / "d" / split / clip_id / "listener.npz").blendshapes
    speaker = synth.clip_speaker(cfg.seed, index, speakers, split)
    draws = synth.redraw_listener(cfg, index, speaker, listeners[li], 3)
    again = synth.redraw_listener(cfg, index, speaker, listeners[li], 3)
    assert draws.shape == (3,) + truth.shape and np.array_equal(draws, again)
    assert draws.min() >= 0.0 and draws.max() <= 1.0
    blink = constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")
    assert not np.allclose(draws[0], draws[1]) and not np.allclose(draws[0, :, blink], truth[:, blink])
    close = constants.ARKIT_BLENDSHAPES.index("mouthClose")  # a constant of every listener
    assert np.allclose(draws[:, :, close], truth[:, close])


def test_sigterm_mid_run_leaves_nothing_behind(tmp_path):
    """SIGTERM (kill, timeout) unwinds like Ctrl-C: the temporary folder is removed, exit code 143."""
    import signal
    import subprocess
    import sys
    import time
    run = subprocess.Popen([sys.executable, "-m", "realm_sim", "dataset", "synth", "--out", str(tmp_path / "d"),
                            "--clips", "400", "--duration-s", "20", "30"], cwd=constants.ROOT_DIR,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(tmp_path.iterdir()) and time.monotonic() < deadline:  # wait for the temporary folder
        time.sleep(0.05)
    time.sleep(0.5)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 128 + signal.SIGTERM and err.strip().endswith("terminated")
    assert list(tmp_path.iterdir()) == []
