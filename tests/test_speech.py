"""espeak-ng through `realm_sim.data.speech`: exact marks, determinism per fresh process, and bad input."""

import json
import re
import sys

import numpy as np
import pytest

from realm_sim import audio, cli
from realm_sim.data import speech
from realm_sim.errors import InputError

SSML = ('<speak>we visited the <mark name="emphasis"/><emphasis level="strong">huge</emphasis>'
        '<mark name="emphasis_end"/> museum <break time="200ms"/> on Sunday.<mark name="end"/></speak>')


def _say_twice_in_a_fresh_process(voice):
    return [speech.speak(SSML, voice, seed=3).samples for _ in range(2)]


def test_marks_words_and_phonemes_come_with_their_sample_positions():
    u = speech.speak(SSML, speech.Voice("en-gb-scotland", "f2"))
    assert u.sample_rate_hz == 22050 and u.samples.dtype == np.float32 and np.abs(u.samples).max() <= 1.0
    assert list(u.marks) == ["emphasis", "emphasis_end", "end"]
    assert 0 < u.marks["emphasis"] < u.marks["emphasis_end"] < u.marks["end"] <= len(u.samples)
    assert len(u.word_starts) == 7 and u.word_starts == sorted(u.word_starts)
    inside = [name for at, name in u.phonemes if u.marks["emphasis"] <= at < u.marks["emphasis_end"]]
    assert "h" in inside and any(name.startswith("'") for name in inside)  # the stressed vowel of "huge"
    loud = np.convolve(u.samples.astype(np.float64) ** 2, np.ones(220) / 220, "same")
    sound_end = np.flatnonzero(loud > 1e-3 * loud.max())[-1]  # 30 dB below the peak
    assert abs(sound_end - u.marks["end"]) < 0.05 * u.sample_rate_hz  # the end mark is where the sound ends


def test_the_same_ssml_gives_the_same_samples_from_a_fresh_process():
    voice = speech.Voice("en-us", "m3", rate_wpm=160, pitch=40)
    with speech.fresh_process_pool(1) as pool:
        first, second = pool.submit(_say_twice_in_a_fresh_process, voice).result()
    with speech.fresh_process_pool(1) as pool:
        again, _ = pool.submit(_say_twice_in_a_fresh_process, voice).result()
    assert np.array_equal(first, again)
    assert len(first) > 0 and second is not None  # the engine's state carries over within one process


@pytest.mark.parametrize("ssml, voice, message", [
    ("<speak>hello <mark name='a'> there</speak>", "en-us", "not well-formed SSML"),
    ("<voice>hello</voice>", "en-us", "root element must be <speak>"),
    ("<speak>   </speak>", "en-us", "the text produced no audio"),
    ("<speak>hello</speak>", "xx-nowhere", "voice 'xx-nowhere' is not installed"),
    ("<speak>hello</speak>", "en-us+nobody", "voice 'en-us+nobody' is not installed"),
])
def test_bad_ssml_text_and_voices_are_named(ssml, voice, message):
    with pytest.raises(InputError, match=re.escape(message)):
        speech.speak(ssml, speech.Voice.parse(voice), label="template.ssml")


def test_dataset_speak_writes_a_wav_and_its_marks_and_refuses_bad_input(tmp_path, capsys):
    ssml = tmp_path / "say.ssml"
    ssml.write_text(SSML)
    out, marks = tmp_path / "say.wav", tmp_path / "marks.json"
    assert cli.main(["dataset", "speak", "--ssml", str(ssml), "--voice", "en-029+m1", "--out", str(out),
                     "--marks", str(marks)]) == 0
    samples, sr = audio.load_wav(out)
    times = json.loads(marks.read_text())
    assert sr == 16000 and 0 < times["marks_s"]["end"] <= len(samples) / sr
    (tmp_path / "broken.ssml").write_text("<speak>hello <emphasis>there</speak>")
    for args, message in ((["--ssml", str(tmp_path / "broken.ssml")], "broken.ssml: not well-formed SSML"),
                          (["--text", "hi", "--voice", "zz"], "voice 'zz' is not installed"),
                          (["--text", " "], "--text: the text produced no audio"),
                          (["--text", "hi", "--out", str(out)], "file exists")):
        target = [] if "--out" in args else ["--out", str(tmp_path / "new.wav")]
        assert cli.main(["dataset", "speak", *args, *target]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert not (tmp_path / "new.wav").exists()


def test_a_missing_synthesiser_is_one_line_saying_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "espeakng_loader", None)  # import fails as if not installed
    speech._engine.cache_clear()
    try:
        assert cli.main(["dataset", "synth", "--out", str(tmp_path / "d"), "--clips", "3"]) == 2
        err = capsys.readouterr().err
        assert "espeak-ng is not installed" in err and "pip install espeakng-loader" in err and err.count("\n") == 1
        assert not (tmp_path / "d").exists() and list(tmp_path.iterdir()) == []
        assert cli.main(["dataset", "synth", "--out", str(tmp_path / "b"), "--clips", "3", "--speaker", "buzz",
                         "--duration-s", "5", "6"]) == 0  # the buzz speaker needs no synthesiser
    finally:
        speech._engine.cache_clear()
