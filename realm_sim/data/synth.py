"""Synthetic dyadic benchmark: speaker audio and motion, a reacting listener, and the hidden truth.

Per clip the speaker talks in phrases separated by pauses, with emphasised words and laughter
bursts. By default the speaker is real synthesised speech (espeak-ng driven by SSML, `speech.py`):
each phrase is one utterance whose `<mark>`s give the exact sample where an emphasised word starts
and where the phrase's sound ends, and phrases are placed so that every pause onset falls on a
frame boundary. Some pauses are long stretches of silence, and every clip has a background bed
(near-silence, room tone, fan noise or distant babble) far below the speech. The buzz speaker of
earlier versions (`speaker="buzz"`: syllable-rate amplitude modulation of a harmonic voice) stays
for comparison. The listener sways and drifts its gaze, nods after pause onsets and emphasis, raises its brows after
emphasis and smiles after laughter, each reaction starting `lag_frames` (+-1 frame jitter) after its
cue with a per-listener probability and amplitude, and blinks as a renewal process (some blinks tied
to pause onsets). Everything is drawn from `numpy.random.default_rng` seeded by (seed, clip), and
every file is written without timestamps, so the same seed gives byte-identical folders.

Conventions (the shared detectors' terms, so the truth can be checked from the signals):
- a cue at frame c starts at time c / fps in the audio (emphasis syllable start, end of speech
  before a pause of >= PAUSE_CUE_MIN_S, laughter start);
- a reaction at frame r has m[r] as its first moved frame, so its velocity ||m[r] - m[r-1]|| jumps at r;
- a blink's start_s and duration_s are the times its eyeBlink crosses 0.5 (50% openness) down and up.
"""

from __future__ import annotations

import collections
import contextlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.signal

from realm_sim import audio, constants
from realm_sim.atomic import output_folder, write_json
from realm_sim.data import sentences, speech
from realm_sim.errors import InputError
from realm_sim.motion import (
    GAZE_CHANNELS,
    FaceMotion,
    gaze_blendshapes,
    save_motion_npz,
)

GENERATOR_VERSION = 2  # 2: the speech speaker (the default), silence and noise stretches
SAMPLE_RATE_HZ = 16000
PAUSE_CUE_MIN_S = 0.45  # silences at least this long start with a pause-onset cue
SHORT_PAUSE_S = (0.12, 0.3)  # hesitations inside a turn: never cues
CUE_SPACING_S = 1.5  # cues are at least this far apart, so reactions do not overlap
SPLIT_FRACTIONS = {"test": 0.15, "ood": 0.15}  # the rest is train
N_SEEN_LISTENERS, N_OOD_LISTENERS, N_SPEAKERS = 8, 4, 10
HEAD_LIMITS_RAD = ((-0.5, 0.3), (-0.5, 0.5), (-0.3, 0.3))  # robot pitch, yaw, roll ranges

B = {name: i for i, name in enumerate(constants.ARKIT_BLENDSHAPES)}


FPS_RANGE = (10.0, 240.0)  # frame rates the generator's timings (2-frame saccades, cue spacing) are meant for
CLIP_S_RANGE = (4.0, 3600.0)  # clip durations, s
MAX_CLIPS = 100_000  # about 1,250 hours at the default durations
SPEAKER_KINDS = ("speech", "buzz")


@dataclass
class SynthConfig:
    clips: int = 240
    seed: int = 0
    lag_frames: int = 8
    fps: float = 30.0
    duration_s: tuple[float, float] = (30.0, 60.0)
    sample_rate_hz: int = SAMPLE_RATE_HZ
    speaker: str = "speech"  # or "buzz", the harmonic speaker of generator version 1


@dataclass
class Speaker:
    speaker_id: str
    f0_hz: float
    syllable_rate_hz: float
    spurt_s: float
    level: float
    emphasis_per_s: float
    laughter_prob: float
    jaw_gain: float
    bob_rad: float


@dataclass
class Listener:
    listener_id: str
    amplitude: float
    reactivity: float
    nod_rad: float
    smile: float
    brow: float
    blink_rate_bpm: float
    blink_duration_s: float
    pause_blink_prob: float
    sway_rad: float
    gaze: float
    pose_offset_rad: tuple[float, float, float]
    rest_smile: float


# --- identities ---------------------------------------------------------------------------------

def make_speakers(rng: np.random.Generator) -> list[Speaker]:
    return [Speaker(f"spk{i:02d}", f0_hz=float(rng.uniform(95, 230)), syllable_rate_hz=float(rng.uniform(3.8, 5.5)),
                    spurt_s=float(rng.uniform(2.0, 4.0)), level=float(rng.uniform(0.18, 0.3)),
                    emphasis_per_s=float(rng.uniform(0.2, 0.35)), laughter_prob=float(rng.uniform(0.08, 0.2)),
                    jaw_gain=float(rng.uniform(0.35, 0.6)), bob_rad=float(rng.uniform(0.02, 0.05)))
            for i in range(N_SPEAKERS)]


def make_listeners(rng: np.random.Generator, n: int, prefix: str) -> list[Listener]:
    out = []
    for i in range(n):
        amp = float(rng.uniform(0.7, 1.3))
        out.append(Listener(
            f"{prefix}{i:02d}", amplitude=amp, reactivity=float(rng.uniform(0.65, 0.95)),
            nod_rad=float(amp * rng.uniform(0.06, 0.11)), smile=float(amp * rng.uniform(0.35, 0.6)),
            brow=float(amp * rng.uniform(0.25, 0.5)), blink_rate_bpm=float(rng.uniform(12.0, 17.5)),
            blink_duration_s=float(rng.uniform(0.26, 0.32)), pause_blink_prob=float(rng.uniform(0.2, 0.45)),
            sway_rad=float(amp * rng.uniform(0.012, 0.025)), gaze=float(rng.uniform(0.1, 0.25)),
            pose_offset_rad=tuple(float(v) for v in rng.uniform([-0.05, -0.08, -0.03], [0.05, 0.08, 0.03])),
            rest_smile=float(rng.uniform(0.0, 0.12))))
    return out


def identities(seed: int, speaker: str = "speech") -> tuple[list, list[Listener]]:
    """The benchmark's speakers and listeners (seen ones, then out-of-domain ones) for `seed`.

    The listeners are the same for both kinds of speaker; speech speakers come from their own stream.
    """
    rng = np.random.default_rng([seed, 2**31 - 1])
    buzz = make_speakers(rng)
    listeners = make_listeners(rng, N_SEEN_LISTENERS, "lst") + make_listeners(rng, N_OOD_LISTENERS, "ood")
    if speaker == "buzz":
        return buzz, listeners
    return make_speech_speakers(np.random.default_rng([seed, 2**31 - 2])), listeners


def clip_speaker(seed: int, index: int, speakers: list, split: str):
    """The speaker of clip `index`: speech speakers held out for ood speak only there."""
    pool = speakers if not isinstance(speakers[0], SpeechSpeaker) else [
        s for s in speakers if s.held_out == (split == "ood")]
    return pool[int(np.random.default_rng([seed, index, 1]).integers(len(pool)))]


# --- the speaker's timeline and waveform ----------------------------------------------------------

def speaker_timeline(rng: np.random.Generator, spk: Speaker, frames: int, fps: float) -> dict:
    """Talk spurts (as syllables), laughter bursts and cues, all on frame boundaries.

    Every silence of PAUSE_CUE_MIN_S or more starts with a pause-onset cue, and cues are at least
    CUE_SPACING_S apart (a turn goes on talking until the spacing allows its pause).
    """
    syllables, laughs, cues = [], [], []  # (start, end, emphasis), (start, end), (frame, type)
    spacing = int(np.ceil(CUE_SPACING_S * fps))
    min_pause = int(np.ceil(PAUSE_CUE_MIN_S * fps)) + 1
    last_cue = -10**9
    f = int(round(rng.uniform(0.3, 1.0) * fps))

    def add_syllable(f: int, allow_emphasis: bool) -> int:
        nonlocal last_cue
        length = max(3, int(round(fps / spk.syllable_rate_hz * rng.uniform(0.75, 1.3))))
        emph = bool(allow_emphasis and f - last_cue >= spacing
                    and rng.random() < 1.6 * spk.emphasis_per_s / spk.syllable_rate_hz)
        if emph:
            length = int(round(length * 1.3))
            cues.append((f, "emphasis"))
            last_cue = f
        syllables.append((f, min(frames, f + length), emph))
        return f + length

    while f < frames - 2 * fps:
        spurt_end = f + int(round(rng.uniform(0.6, 1.4) * spk.spurt_s * fps))
        while f < min(spurt_end, frames - 2 * fps):
            f = add_syllable(f, allow_emphasis=spurt_end - f > 0.5 * fps)
            if rng.random() < 0.12 and f < spurt_end:  # a hesitation inside the turn: never a cue
                f += int(round(rng.uniform(*SHORT_PAUSE_S) * fps))
        if rng.random() < spk.laughter_prob and f - last_cue >= spacing and f < frames - 4 * fps:
            start = f + int(round(rng.uniform(0.15, 0.3) * fps))
            f = start + int(round(rng.uniform(0.6, 1.2) * fps))
            laughs.append((start, f))
            cues.append((start, "laughter"))
            last_cue = start
        while f - last_cue < spacing and f < frames - min_pause:  # talk on until a cue may follow
            f = add_syllable(f, allow_emphasis=False)
        if f >= frames - min_pause:  # no room for a pause: talk to the end
            while f < frames:
                f = add_syllable(f, allow_emphasis=False)
            break
        cues.append((f, "pause_onset"))
        last_cue = f
        f += int(np.clip(rng.lognormal(np.log(0.8), 0.45) * fps, min_pause, 2.5 * fps))
    return {"syllables": syllables, "laughs": laughs, "cues": sorted(cues)}


def synthesize_speech(rng: np.random.Generator, spk: Speaker, timeline: dict, frames: int, fps: float,
                      sr: int) -> tuple[np.ndarray, np.ndarray]:
    """The waveform (n samples, float32) and the speech envelope at frame times (frames)."""
    n = int(np.ceil(frames * sr / fps))
    t = np.arange(n) / sr
    env = np.zeros(n)
    f0 = np.full(n, spk.f0_hz)
    syl = timeline["syllables"]
    if syl:
        starts = np.array([s for s, _, _ in syl]) / fps
        ends = np.array([e for _, e, _ in syl]) / fps
        emph = np.array([e for _, _, e in syl])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(syl) - 1)
        inside = (t >= starts[idx]) & (t < ends[idx])
        u = np.clip((t - starts[idx]) / (ends[idx] - starts[idx]), 0.0, 1.0)
        gain = np.where(emph, 2.0, 1.0) * rng.uniform(0.75, 1.1, len(syl))
        shape = 0.12 + 0.88 * np.sin(np.pi * np.sqrt(u))
        env = np.where(inside, gain[idx] * shape, 0.0)
        # Pitch: per-syllable offsets, a slow declination, a rise-fall inside each syllable, emphasis peaks.
        offsets = 1.0 + 0.05 * rng.standard_normal(len(syl))
        decline = 1.08 - 0.16 * ((t * 0.25) % 1.0)
        f0 = spk.f0_hz * offsets[idx] * decline * (1.0 + 0.05 * np.sin(np.pi * u)) * np.where(emph[idx], 1.4, 1.0)
    phase = 2.0 * np.pi * np.cumsum(f0) / sr
    two_cos, s_prev, s_k = 2.0 * np.cos(phase), np.zeros(n), np.sin(phase)
    voiced = s_k.copy()
    for k in range(2, 11):  # sin(k phase) by the Chebyshev recurrence: 10 harmonics, 1/k roll-off
        s_prev, s_k = s_k, two_cos * s_k - s_prev
        voiced += s_k / k
    noise = rng.standard_normal(n)
    speech = env * (0.8 * voiced + 0.15 * noise)
    for start, end in timeline["laughs"]:  # "ha" pulses: breathy, high and falling pitch
        i0, i1 = int(np.ceil(start * sr / fps)), min(n, int(np.ceil(end * sr / fps)))
        tl = np.arange(i1 - i0) / sr
        pulse_hz = rng.uniform(4.0, 5.0)
        pulse = np.clip(np.sin(np.pi * ((tl * pulse_hz) % 1.0) / 0.7), 0.0, None) * ((tl * pulse_hz) % 1.0 < 0.7)
        pitch = spk.f0_hz * 1.7 * (1.0 - 0.25 * tl / max(tl[-1], 1e-3))
        ph = 2.0 * np.pi * np.cumsum(pitch) / sr
        burst = 0.5 * np.sin(ph) + 0.25 * np.sin(2 * ph) + 0.6 * noise[i0:i1]
        speech[i0:i1] += 1.5 * pulse * burst
    samples = spk.level * speech / 2.0 + 1e-3 * rng.standard_normal(n)
    env_frames = np.interp((np.arange(frames) + 0.5) / fps, t, env)
    return samples.astype(np.float32), env_frames


# --- the speech speaker -----------------------------------------------------------------------------

ACCENTS = ("en-us", "en", "en-gb-scotland", "en-029", "en-gb-x-rp", "en-us-nyc", "en-gb-x-gbclan", "en-gb-x-gbcwmd")
VARIANTS = {"female": ("f1", "f2", "f3", "f4", "f5"), "male": ("m1", "m2", "m3", "m4", "m5", "m6", "m7")}
N_SPEECH_SPEAKERS, N_OOD_SPEAKERS = 12, 3  # the last N_OOD_SPEAKERS speak only in the ood split
BEDS = ("quiet", "room", "fan", "babble")  # the background under every clip
BED_LEVEL_DB = {"quiet": (-62.0, -55.0), "room": (-48.0, -38.0), "fan": (-44.0, -34.0), "babble": (-40.0, -32.0)}
STRETCH_PROB, STRETCH_S = 0.12, (3.0, 10.0)  # a pause is a long stretch of silence with this probability
HESITATION_S = (0.12, 0.28)  # gaps inside a turn (between phrases or `<break>`s in one): never cues
END_FADE_S = 0.005  # a phrase's audio ends this long after its end mark
VOWEL_INITIALS = "aeiouAEIOUV@03"  # espeak-ng's English vowel mnemonics start with one of these


@dataclass
class SpeechSpeaker:
    speaker_id: str
    language: str
    variant: str
    gender: str
    rate_wpm: int
    pitch: int
    pitch_range: int
    laugh_f0_hz: float
    level: float  # RMS of the speech while sounding
    emphasis_prob: float  # per phrase
    two_clause_prob: float
    laughter_prob: float  # per phrase end
    jaw_gain: float
    bob_rad: float
    held_out: bool

    @property
    def voice(self) -> speech.Voice:
        return speech.Voice(self.language, self.variant, self.rate_wpm, self.pitch, self.pitch_range)


def make_speech_speakers(rng: np.random.Generator) -> list[SpeechSpeaker]:
    """Twelve voices, women's and men's in turn, over every accent; the last three are held out for ood."""
    languages = list(rng.permutation(ACCENTS)) + list(rng.choice(ACCENTS, N_SPEECH_SPEAKERS - len(ACCENTS)))
    out, used = [], set()
    for i, language in enumerate(languages):
        gender = ("female", "male")[i % 2]
        variant = str(rng.choice(VARIANTS[gender]))
        while (language, variant) in used:
            variant = str(rng.choice(VARIANTS[gender]))
        used.add((language, variant))
        female = gender == "female"
        out.append(SpeechSpeaker(
            f"spk{i:02d}", str(language), variant, gender, rate_wpm=int(rng.integers(145, 186)),
            pitch=int(rng.integers(50, 76) if female else rng.integers(25, 51)), pitch_range=int(rng.integers(40, 81)),
            laugh_f0_hz=float(rng.uniform(190, 240) if female else rng.uniform(110, 150)),
            level=float(rng.uniform(0.05, 0.1)), emphasis_prob=float(rng.uniform(0.6, 0.9)),
            two_clause_prob=float(rng.uniform(0.15, 0.4)), laughter_prob=float(rng.uniform(0.08, 0.2)),
            jaw_gain=float(rng.uniform(0.35, 0.6)), bob_rad=float(rng.uniform(0.02, 0.05)),
            held_out=i >= N_SPEECH_SPEAKERS - N_OOD_SPEAKERS))
    return out


def phrase_ssml(phrase: sentences.Phrase, emphasis: int | None, hesitations_ms: dict[int, int]) -> str:
    """SSML of one phrase: marks around the emphasised word (stressed, higher and louder) and at the end.

    The end mark follows a full stop but precedes "?", "!" and ",": espeak-ng emits a mark written
    after those (or before a full stop) only after the clause's closing pause, 0.15 to 0.4 s past the
    end of the sound; so placed, the mark sits within a few ms of it (measured over the voices).
    """
    parts = []
    for i, word in enumerate(phrase.words):
        if i == emphasis:
            word = ('<mark name="emphasis"/><prosody pitch="+35%" volume="+60%"><emphasis level="strong">'
                    f'{word}</emphasis></prosody><mark name="emphasis_end"/>')
        parts.append(word)
        if i in hesitations_ms:
            parts.append(f'<break time="{hesitations_ms[i]}ms"/>')
    end = '<mark name="end"/>'
    closing = phrase.ending + end if phrase.ending == "." else end + phrase.ending
    return f'<speak>{" ".join(parts)}{closing}</speak>'


def _draw_phrase(rng: np.random.Generator, spk: SpeechSpeaker) -> dict:
    """What a phrase will say: its words, up to three words to try emphasising (none for a plain phrase),
    hesitations and the synthesiser seed."""
    p = sentences.phrase(rng, 1 + int(rng.random() < spk.two_clause_prob))
    emphases = ([int(i) for i in rng.permutation(p.emphasis_candidates)[:3]] if rng.random() < spk.emphasis_prob
                else [])
    hesitations = {i: int(rng.integers(*[int(1000 * h) for h in HESITATION_S])) for i in p.clause_ends
                   if rng.random() < 0.35}
    return {"phrase": p, "emphases": emphases, "hesitations_ms": hesitations, "seed": int(rng.integers(2**31))}


def _say(spk: SpeechSpeaker, plan: dict, emphasis: int | None, sr: int) -> dict | None:
    """A planned phrase synthesised and resampled to `sr`: audio cut at its end mark, and the emphasised
    word's start, stressed-vowel onset and end in samples (from the word and phoneme events); None in
    the rare case that espeak-ng drops one of the marks."""
    p = plan["phrase"]
    ssml = phrase_ssml(p, emphasis, plan["hesitations_ms"])
    u = speech.speak(ssml, spk.voice, plan["seed"], label=f"speaker {spk.speaker_id}'s phrase")
    wanted = {"end"} | ({"emphasis", "emphasis_end"} if emphasis is not None else set())
    if not wanted <= set(u.marks):
        return None
    scale = sr / u.sample_rate_hz
    end = u.marks["end"] * scale
    x = audio.resample(u.samples, u.sample_rate_hz, sr).astype(np.float64)[:int(np.ceil(end + END_FADE_S * sr))]
    x[int(np.ceil(end)):] *= np.linspace(1.0, 0.0, len(x) - int(np.ceil(end)))
    said = {"audio": x, "end": end, "text": " ".join(p.words) + p.ending, "emphasis": None}
    if emphasis is not None:
        start = min((w for w in u.word_starts if w >= u.marks["emphasis"]), default=u.marks["emphasis"])
        inside = [(at, name) for at, name in u.phonemes if start <= at < u.marks["emphasis_end"]]
        stressed = [at for at, name in inside if name.startswith("'")] + [
            at for at, name in inside if name[:1] in VOWEL_INITIALS] + [start]
        said["emphasis"] = {"start": start * scale, "stress": stressed[0] * scale,
                            "end": u.marks["emphasis_end"] * scale, "word": p.words[emphasis]}
    return said


def speech_timeline(rng: np.random.Generator, spk: SpeechSpeaker, frames: int, fps: float, sr: int) -> dict:
    """Phrases, laughter bursts, stretches and cues of one clip, cues on frame boundaries.

    A phrase is placed so that its end mark (the end of its sound) falls on a frame boundary: that
    frame is the pause-onset cue when a silence of PAUSE_CUE_MIN_S or more follows. An emphasised
    word's cue is the first frame boundary after the onset of its stressed vowel (where its pitch
    accent is heard; a word's first consonant may be a silent closure). Cues are at least CUE_SPACING_S apart: a
    phrase ending too soon after the last cue is followed by a hesitation and more talk, and an
    emphasis that would break the spacing is spoken plainly instead. Near the clip's end, a turn that
    is still going on talks to the end (the last phrase runs past it or ends too close to it for a
    pause), so every silence of PAUSE_CUE_MIN_S or more starts with a cue.
    """
    phrases, laughs, cues, words, stretches = [], [], [], [], []
    spacing = int(np.ceil(CUE_SPACING_S * fps))
    min_pause = int(np.ceil(PAUSE_CUE_MIN_S * fps)) + 1
    frame_samples = sr / fps
    last_cue = -10**9
    cursor = rng.uniform(0.3, 1.0) * sr  # sample where the next sound may start
    talking = False  # the last sound was not followed by a pause cue: the turn goes on
    while True:
        plan = _draw_phrase(rng, spk)
        said = None
        for emphasis in plan["emphases"]:  # the first candidate word whose cue keeps the rules
            said = _say(spk, plan, emphasis, sr)
            if said is not None:
                end_frame = int(np.ceil((cursor + said["end"]) / frame_samples))
                start = int(round(end_frame * frame_samples - said["end"]))
                cue = int(np.ceil((start + said["emphasis"]["stress"]) / frame_samples))
                if (cue - last_cue >= spacing and end_frame - cue >= spacing
                        and cue * frame_samples < start + said["emphasis"]["end"]):
                    break
                said = None
        if said is None:  # said plainly: no emphasis keeps the rules (or espeak-ng lost a mark)
            said = _say(spk, plan, None, sr)
            if said is None:
                continue
        end_frame = int(np.ceil((cursor + said["end"]) / frame_samples))
        start = int(round(end_frame * frame_samples - said["end"]))
        if end_frame > frames - min_pause and not talking:
            break  # the clip ends in the pause after the last cue
        phrases.append({"start": start, "audio": said["audio"], "text": said["text"]})
        if said["emphasis"] is not None and int(np.ceil((start + said["emphasis"]["stress"]) / frame_samples)) < frames:
            w = said["emphasis"]
            cue = int(np.ceil((start + w["stress"]) / frame_samples))
            cues.append((cue, "emphasis"))
            words.append({"word": w["word"], "start_s": (start + w["start"]) / sr,
                          "stress_s": (start + w["stress"]) / sr, "end_s": (start + w["end"]) / sr, "frame": cue})
            last_cue = cue
        if end_frame > frames - min_pause:
            break  # talked to the end
        gap = rng.uniform(*HESITATION_S) * sr
        talking = True
        if end_frame - last_cue < spacing:  # too soon for a cue: a hesitation, and the turn goes on
            cursor = end_frame * frame_samples + gap
            continue
        if rng.random() < spk.laughter_prob and end_frame + 4 * fps < frames - min_pause:
            laugh_start = int(np.ceil((end_frame * frame_samples + gap) / frame_samples))
            laugh_end = laugh_start + int(round(rng.uniform(0.6, 1.2) * fps))
            laughs.append((laugh_start, laugh_end))
            cues.append((laugh_start, "laughter"))
            last_cue = laugh_start
            cursor = laugh_end * frame_samples + rng.uniform(*HESITATION_S) * sr  # talk on after laughing
            continue
        cues.append((end_frame, "pause_onset"))
        last_cue, talking = end_frame, False
        if rng.random() < STRETCH_PROB:
            pause = int(round(rng.uniform(*STRETCH_S) * fps))
            stretches.append((end_frame, min(frames, end_frame + pause)))
        else:
            pause = int(np.clip(rng.lognormal(np.log(0.8), 0.45) * fps, min_pause, 2.5 * fps))
        cursor = (end_frame + pause) * frame_samples
    return {"phrases": phrases, "laughs": laughs, "cues": sorted(cues), "emphasised_words": words,
            "stretches": stretches}


def _pink_noise(rng: np.random.Generator, n: int, sr: int, exponent: float) -> np.ndarray:
    """Noise whose power falls as 1 / f**exponent above 20 Hz, unit RMS."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / sr)
    spectrum /= np.maximum(f, 20.0) ** (exponent / 2.0)
    x = np.fft.irfft(spectrum, n)
    return x / max(float(np.std(x)), 1e-12)


def background_bed(rng: np.random.Generator, kind: str, n: int, sr: int, seen: list[SpeechSpeaker]) -> np.ndarray:
    """Background noise of one kind at unit RMS: room tone, fan noise (hum and broadband), or distant babble."""
    if kind in ("quiet", "room"):
        return _pink_noise(rng, n, sr, 0.0 if kind == "quiet" else 1.0)
    if kind == "fan":
        t = np.arange(n) / sr
        hum_hz = float(rng.choice([50.0, 60.0]))
        hum = sum(np.sin(2 * np.pi * k * hum_hz * t + rng.uniform(0, 2 * np.pi)) / k for k in (1, 2, 3))
        broadband = scipy.signal.sosfilt(scipy.signal.butter(2, rng.uniform(400, 900), fs=sr, output="sos"),
                                         _pink_noise(rng, n, sr, 1.0))
        x = broadband / np.std(broadband) + 0.5 * hum * (1.0 + 0.1 * np.sin(2 * np.pi * rng.uniform(0.2, 1.0) * t))
        return x / np.std(x)
    babble = np.zeros(n)
    for _ in range(6):  # six talkers, each speaking without pause
        talker = seen[int(rng.integers(len(seen)))]
        at = -int(rng.uniform(0, 2.0) * sr)
        while at < n:
            said = _say(talker, _draw_phrase(rng, talker), None, sr)
            said = said["audio"] if said is not None else np.zeros(int(0.5 * sr))
            lo, hi = max(at, 0), min(n, at + len(said))
            if hi > lo:
                babble[lo:hi] += said[lo - at:hi - at]
            at += len(said)
    return babble / max(float(np.std(babble)), 1e-12)


def speech_audio(rng: np.random.Generator, spk: SpeechSpeaker, timeline: dict, frames: int, fps: float, sr: int,
                 seen: list[SpeechSpeaker]) -> tuple[np.ndarray, np.ndarray, str]:
    """The clip's waveform (float32), the speech envelope at frame times and the background bed's kind."""
    n = int(np.ceil(frames * sr / fps))
    voice = np.zeros(n)
    for ph in timeline["phrases"]:
        end = min(n, ph["start"] + len(ph["audio"]))
        voice[ph["start"]:end] += ph["audio"][:end - ph["start"]]
    sounding = np.abs(voice) > 1e-4
    voice *= spk.level / max(float(np.sqrt(np.mean(voice[sounding] ** 2))) if sounding.any() else 1.0, 1e-9)
    for start, end in timeline["laughs"]:  # "ha" pulses: breathy, high and falling pitch
        i0, i1 = int(np.ceil(start * sr / fps)), min(n, int(np.ceil(end * sr / fps)))
        tl = np.arange(i1 - i0) / sr
        pulse_hz = rng.uniform(4.0, 5.0)
        pulse = np.clip(np.sin(np.pi * ((tl * pulse_hz) % 1.0) / 0.7), 0.0, None) * ((tl * pulse_hz) % 1.0 < 0.7)
        ph = 2.0 * np.pi * np.cumsum(spk.laugh_f0_hz * (1.0 - 0.25 * tl / max(tl[-1], 1e-3))) / sr
        burst = pulse * (0.5 * np.sin(ph) + 0.25 * np.sin(2 * ph) + 0.6 * rng.standard_normal(len(tl)))
        voice[i0:i1] += 1.2 * spk.level * burst / max(float(np.sqrt(np.mean(burst ** 2))), 1e-9)
    kind = BEDS[int(rng.integers(len(BEDS)))]
    level = spk.level * 10.0 ** (rng.uniform(*BED_LEVEL_DB[kind]) / 20.0)
    samples = voice + level * background_bed(rng, kind, n, sr, seen)
    hop = sr / fps
    rms = np.array([np.sqrt(np.mean(voice[int(k * hop):max(int(k * hop) + 1, int((k + 1) * hop))] ** 2))
                    for k in range(frames)])
    return samples.astype(np.float32), np.clip(rms / spk.level, 0.0, 2.0), kind


# --- motion --------------------------------------------------------------------------------------

def _tau(frames: int, fps: float, r: int) -> np.ndarray:
    """Time since a reaction starting at frame r, such that m[r] is its first moved frame."""
    return (np.arange(frames) - r + 1) / fps


def _pulse(tau: np.ndarray, rise_s: float, hold_s: float, fall_s: float) -> np.ndarray:
    """0 -> 1 (quarter sine, fast start) -> hold -> 1 -> 0 (raised cosine); 0 outside."""
    out = np.zeros_like(tau)
    a = (tau > 0) & (tau <= rise_s)
    out[a] = np.sin(0.5 * np.pi * tau[a] / rise_s)
    out[(tau > rise_s) & (tau <= rise_s + hold_s)] = 1.0
    c = (tau > rise_s + hold_s) & (tau < rise_s + hold_s + fall_s)
    out[c] = 0.5 * (1.0 + np.cos(np.pi * (tau[c] - rise_s - hold_s) / fall_s))
    return out


def _nod(tau: np.ndarray, dip_s: float, dips: int) -> np.ndarray:
    """Head-pitch nod (unit amplitude, down = negative): one or two dips of `dip_s`, the second smaller."""
    out = np.zeros_like(tau)
    for d, gain in zip(range(dips), (1.0, 0.55)):
        m = (tau > d * dip_s) & (tau <= (d + 1) * dip_s)
        out[m] = -gain * np.sin(np.pi * (tau[m] - d * dip_s) / dip_s)
    return out


def _smooth_noise(rng: np.random.Generator, frames: int, fps: float, cutoff_hz: float, dims: int) -> np.ndarray:
    """Low-pass Gaussian noise (frames x dims) with unit standard deviation per column."""
    sos = scipy.signal.butter(2, cutoff_hz, fs=fps, output="sos")
    x = scipy.signal.sosfiltfilt(sos, rng.standard_normal((frames + 2 * int(fps * 4), dims)), axis=0)
    x = x[int(fps * 4):int(fps * 4) + frames]
    return x / np.maximum(x.std(axis=0, keepdims=True), 1e-9)


def _gaze(rng: np.random.Generator, frames: int, fps: float, spread: float, out: np.ndarray) -> None:
    """Fixations with quick saccades plus drift, written into the eyeLook blendshapes of `out`."""
    gaze = np.zeros((frames, 2))  # yaw (+ = to the face's left), pitch (+ = up)
    k = 0
    target = np.zeros(2)
    while k < frames:
        nxt = min(frames, k + int(rng.uniform(0.6, 3.0) * fps))
        new = np.clip(rng.normal(0.0, spread, 2), -0.5, 0.5)
        ramp = np.clip((np.arange(nxt - k) + 1) / 2.0, 0.0, 1.0)[:, None]  # 2-frame saccade
        gaze[k:nxt] = target + (new - target) * ramp
        target, k = new, nxt
    gaze += 0.03 * _smooth_noise(rng, frames, fps, 0.5, 2)
    columns = [B[name] for name in GAZE_CHANNELS]
    out[:, columns] = gaze_blendshapes(gaze)[:, columns]


def _blink(rng: np.random.Generator, start_s: float, duration_s: float, base: float) -> dict:
    """Shape of one blink whose eyeBlink crosses 0.5 at start_s (down) and start_s + duration_s (up)."""
    peak = rng.uniform(0.9, 1.0)
    c = (0.5 - base) / (peak - base)  # the crossing on the unit shape
    close_s = rng.uniform(0.07, 0.1)
    open_s = close_s * rng.uniform(2.2, 3.2)
    u_close = np.arccos(1.0 - 2.0 * c) / np.pi  # share of the closing before the crossing
    v_open = np.arccos(2.0 * c - 1.0) / np.pi  # share of the opening before the crossing
    hold_s = duration_s - close_s * (1.0 - u_close) - open_s * v_open
    if hold_s < 0:  # too short for this closing speed: shorten both phases
        scale = duration_s / (close_s * (1.0 - u_close) + open_s * v_open)
        close_s, open_s, hold_s = close_s * scale, open_s * scale, 0.0
    return {"t0": start_s - close_s * u_close, "close_s": close_s, "hold_s": hold_s, "open_s": open_s,
            "peak": peak, "start_s": start_s, "duration_s": duration_s}


def _blink_signal(blinks: list[dict], frames: int, fps: float, base: float) -> np.ndarray:
    """eyeBlink at the frame times: base + (peak - base) x (raised-cosine close, hold, raised-cosine open)."""
    t = np.arange(frames) / fps
    out = np.full(frames, base)
    for b in blinks:
        u = t - b["t0"]
        s = np.zeros(frames)
        a = (u > 0) & (u <= b["close_s"])
        s[a] = 0.5 * (1.0 - np.cos(np.pi * u[a] / b["close_s"]))
        s[(u > b["close_s"]) & (u <= b["close_s"] + b["hold_s"])] = 1.0
        o = (u > b["close_s"] + b["hold_s"]) & (u < b["close_s"] + b["hold_s"] + b["open_s"])
        s[o] = 0.5 * (1.0 + np.cos(np.pi * (u[o] - b["close_s"] - b["hold_s"]) / b["open_s"]))
        out += (b["peak"] - base) * s
    return out


def blink_schedule(rng: np.random.Generator, rate_bpm: float, duration_s: float, clip_s: float,
                   tied_s: list[float], base: float) -> list[dict]:
    """Blinks of a renewal process (gamma intervals, shape 3) plus blinks tied to given times.

    A renewal blink within 0.8 s of a tied one is dropped; every blink lies inside the clip.
    """
    mean_gap = 60.0 / rate_bpm
    times, t = [], rng.uniform(0.2, mean_gap)
    while t < clip_s:
        times.append((t, None))
        t += max(0.6, rng.gamma(3.0, mean_gap / 3.0))
    times = [(s, None) for s, _ in times if all(abs(s - x) > 0.8 for x in tied_s)]
    times += [(s, i) for i, s in enumerate(tied_s)]
    out = []
    for start, tied in sorted(times):
        dur = float(np.clip(rng.normal(duration_s, 0.035), 0.2, 0.42))
        b = _blink(rng, start, dur, base)
        if b["t0"] > 0.1 and b["t0"] + b["close_s"] + b["hold_s"] + b["open_s"] < clip_s - 0.1 and (
                not out or start > out[-1]["start_s"] + out[-1]["duration_s"] + 0.3):
            b["tied_to_cue"] = tied
            out.append(b)
    return out


# The channel that shows each reaction type (as `listener_motion` draws it) and the sign of its rise:
# (motion block, column in that block, sign); a nod dips the head's pitch.
REACTION_CHANNELS = {"brow_raise": ("expression", B["browInnerUp"], 1.0),
                     "smile": ("expression", B["mouthSmileLeft"], 1.0), "nod": ("pose", 0, -1.0)}
# The reactions each cue type may trigger, with the weight of the listener's reactivity for each.
REACTIONS_TO_CUE = {"pause_onset": (("nod", 0.85),), "emphasis": (("nod", 1.0), ("brow_raise", 0.8)),
                    "laughter": (("smile", 1.1),)}
# The cue types that can trigger each reaction.
CUES_OF_REACTION = {reaction: tuple(cue for cue, pairs in REACTIONS_TO_CUE.items() if reaction in dict(pairs))
                    for reaction in REACTION_CHANNELS}
# Every blendshape that `listener_motion` moves in a brow raise or a smile.
REACTING_BLENDSHAPES = ("browInnerUp", "browOuterUpLeft", "browOuterUpRight", "eyeWideLeft", "eyeWideRight",
                        "mouthSmileLeft", "mouthSmileRight", "cheekSquintLeft", "cheekSquintRight", "eyeSquintLeft",
                        "eyeSquintRight")


def listener_motion(rng: np.random.Generator, lst: Listener, cues: list[tuple[int, str]], frames: int,
                    fps: float, lag_frames: int) -> tuple[np.ndarray, np.ndarray, list[dict], list[dict]]:
    """(blendshapes T x 52, head T x 3 rad, reactions, blinks) of a listener reacting to the cues."""
    x = np.zeros((frames, 52))
    head = np.asarray(lst.pose_offset_rad) + lst.sway_rad * np.array([1.0, 1.3, 0.6]) * _smooth_noise(
        rng, frames, fps, 0.3, 3)
    _gaze(rng, frames, fps, lst.gaze, x)
    x[:, [B["mouthSmileLeft"], B["mouthSmileRight"]]] = lst.rest_smile + 0.02 * _smooth_noise(rng, frames, fps, 0.2, 1)
    x[:, B["mouthClose"]] = 0.05
    x[:, B["jawOpen"]] = 0.03 + 0.01 * _smooth_noise(rng, frames, fps, 0.3, 1)[:, 0]
    x[:, [B["browDownLeft"], B["browDownRight"]]] = 0.05 + 0.02 * _smooth_noise(rng, frames, fps, 0.3, 1)
    reactions, tied_s = [], []
    for i, (c, kind) in enumerate(cues):
        for reaction, weight in REACTIONS_TO_CUE[kind]:
            if rng.random() >= min(1.0, lst.reactivity * weight):
                continue
            lag = lag_frames + int(rng.choice([-1, 0, 0, 1]))
            r = c + lag
            if r >= frames - 1:
                continue
            tau = _tau(frames, fps, r)
            gain = lst.amplitude * rng.uniform(0.7, 1.3)
            if reaction == "nod":
                head[:, 0] += lst.nod_rad / lst.amplitude * gain * _nod(tau, rng.uniform(0.25, 0.35),
                                                                        1 + int(rng.random() < 0.35))
            elif reaction == "brow_raise":
                p = lst.brow / lst.amplitude * gain * _pulse(tau, 0.12, rng.uniform(0.25, 0.5), 0.5)
                x[:, B["browInnerUp"]] += p
                x[:, [B["browOuterUpLeft"], B["browOuterUpRight"]]] += 0.8 * p[:, None]
                x[:, [B["eyeWideLeft"], B["eyeWideRight"]]] += 0.25 * p[:, None]
            else:
                p = lst.smile / lst.amplitude * gain * _pulse(tau, 0.25, rng.uniform(0.8, 1.6), 0.6)
                x[:, [B["mouthSmileLeft"], B["mouthSmileRight"]]] += p[:, None]
                x[:, [B["cheekSquintLeft"], B["cheekSquintRight"]]] += 0.5 * p[:, None]
                x[:, [B["eyeSquintLeft"], B["eyeSquintRight"]]] += 0.3 * p[:, None]
            reactions.append({"type": reaction, "cue": i, "frame": int(r), "time_s": r / fps, "lag_frames": lag})
        if kind == "pause_onset" and rng.random() < lst.pause_blink_prob:
            tied_s.append((c + lag_frames) / fps + rng.uniform(0.05, 0.2))
    base = rng.uniform(0.03, 0.1)
    blinks = blink_schedule(rng, lst.blink_rate_bpm, lst.blink_duration_s, frames / fps, tied_s, base)
    eye = _blink_signal(blinks, frames, fps, base) + 0.004 * _smooth_noise(rng, frames, fps, 1.0, 1)[:, 0]
    x[:, B["eyeBlinkLeft"]] = x[:, B["eyeBlinkRight"]] = eye
    blink_truth = [{"start_s": round(b["start_s"], 6), "duration_s": round(b["duration_s"], 6),
                    "tied_to_cue": None if b["tied_to_cue"] is None else int(b["tied_to_cue"])} for b in blinks]
    return np.clip(x, 0.0, 1.0), _clip_head(head), reactions, blink_truth


def _clip_head(head: np.ndarray) -> np.ndarray:
    lo, hi = np.array(HEAD_LIMITS_RAD).T
    return np.clip(head, lo, hi)


def speaker_motion(rng: np.random.Generator, spk: Speaker, timeline: dict, env_frames: np.ndarray,
                   frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Speaker blendshapes and head driven loosely by their own speech: jaw with energy, bobs at emphasis."""
    x = np.zeros((frames, 52))
    jaw = np.clip(spk.jaw_gain * env_frames / 1.2 + 0.02 * _smooth_noise(rng, frames, fps, 2.0, 1)[:, 0], 0, 1)
    x[:, B["jawOpen"]] = jaw
    x[:, [B["mouthLowerDownLeft"], B["mouthLowerDownRight"]]] = 0.4 * jaw[:, None]
    x[:, B["mouthFunnel"]] = np.clip(0.15 * _smooth_noise(rng, frames, fps, 3.0, 1)[:, 0], 0, 1) * (jaw > 0.1)
    head = 0.025 * np.array([1.0, 1.5, 0.6]) * _smooth_noise(rng, frames, fps, 0.4, 3)
    _gaze(rng, frames, fps, 0.15, x)
    for c, kind in timeline["cues"]:
        tau = _tau(frames, fps, c)
        if kind == "emphasis":
            head[:, 0] += spk.bob_rad * _nod(tau, 0.25, 1)
            p = 0.3 * _pulse(tau, 0.1, 0.2, 0.3)
            x[:, B["browInnerUp"]] += p
            x[:, [B["browOuterUpLeft"], B["browOuterUpRight"]]] += 0.7 * p[:, None]
    for start, end in timeline["laughs"]:
        p = 0.6 * _pulse(_tau(frames, fps, start), 0.15, (end - start) / fps, 0.5)
        x[:, [B["mouthSmileLeft"], B["mouthSmileRight"]]] += p[:, None]
        x[:, [B["cheekSquintLeft"], B["cheekSquintRight"]]] += 0.5 * p[:, None]
    base = 0.05
    blinks = blink_schedule(rng, 20.0, 0.27, frames / fps, [], base)
    x[:, B["eyeBlinkLeft"]] = x[:, B["eyeBlinkRight"]] = _blink_signal(blinks, frames, fps, base)
    return np.clip(x, 0.0, 1.0), _clip_head(head)


# --- clips and the data set ----------------------------------------------------------------------

def plan_splits(config: SynthConfig) -> list[tuple[str, str, int]]:
    """(clip_id, split, listener index) per clip: test and ood about 15% each, the rest train."""
    n = config.clips
    if not 3 <= n <= MAX_CLIPS:
        raise InputError(f"--clips must be 3 (one per split: train, test, ood) to {MAX_CLIPS}, got {n}")
    n_test = max(1, int(round(SPLIT_FRACTIONS["test"] * n)))
    n_ood = max(1, int(round(SPLIT_FRACTIONS["ood"] * n)))
    n_train = n - n_test - n_ood
    seen = min(N_SEEN_LISTENERS, n_train)  # every test listener also appears in train
    plan = []
    for i in range(n):
        if i < n_train:
            split, listener = "train", i % seen
        elif i < n_train + n_test:
            split, listener = "test", (i - n_train) % seen
        else:
            split, listener = "ood", N_SEEN_LISTENERS + (i - n_train - n_test) % N_OOD_LISTENERS
        plan.append((f"clip_{i:04d}", split, listener))
    return plan


def _clip_timeline(config: SynthConfig, index: int, speaker) -> tuple:
    """(rng, frames, the speaker's timeline) of clip `index`, the rng left where the speech draws from it."""
    rng = np.random.default_rng([config.seed, index])
    frames = int(round(rng.uniform(*config.duration_s) * config.fps))
    if config.speaker == "buzz":
        return rng, frames, speaker_timeline(rng, speaker, frames, config.fps)
    return rng, frames, speech_timeline(rng, speaker, frames, config.fps, config.sample_rate_hz)


def generate_clip(config: SynthConfig, index: int, speaker, listener: Listener) -> dict:
    """One clip's arrays and truth, drawn from the rng seeded by (seed, index).

    With the speech speaker, call it in a fresh process (`speech.fresh_process_pool`, as
    `generate_dataset` and `draw_clip` do): espeak-ng's output depends on what it said before.
    """
    rng, frames, timeline = _clip_timeline(config, index, speaker)
    fps = config.fps
    extra = {}
    if config.speaker == "buzz":
        samples, env = synthesize_speech(rng, speaker, timeline, frames, fps, config.sample_rate_hz)
    else:
        seen = [s for s in identities(config.seed)[0] if not s.held_out]
        samples, env, bed = speech_audio(rng, speaker, timeline, frames, fps, config.sample_rate_hz, seen)
        extra = {"background": bed,
                 "stretches": [{"start_s": a / fps, "end_s": b / fps} for a, b in timeline["stretches"]],
                 "emphasised_words": timeline["emphasised_words"],
                 "phrases": [{"start_s": ph["start"] / config.sample_rate_hz, "text": ph["text"]}
                             for ph in timeline["phrases"]]}
    spk_x, spk_r = speaker_motion(rng, speaker, timeline, env, frames, fps)
    lst_x, lst_r, reactions, blinks = listener_motion(rng, listener, timeline["cues"], frames, fps,
                                                      config.lag_frames)
    duration_s = frames / fps
    truth = {
        "fps": fps, "frames": frames, "duration_s": duration_s, "lag_frames": config.lag_frames,
        "lag_jitter_frames": [-1, 1], "speaker_id": speaker.speaker_id, "listener_id": listener.listener_id,
        "cues": [{"type": kind, "frame": int(c), "time_s": c / fps} for c, kind in timeline["cues"]],
        "reactions": reactions,
        "laughter": [{"start_s": s / fps, "end_s": e / fps} for s, e in timeline["laughs"]],
        "blinks": blinks,
        "blink_rate_bpm": 60.0 * len(blinks) / duration_s,
        "blink_duration_ms": 1000.0 * float(np.mean([b["duration_s"] for b in blinks])) if blinks else None,
        **extra,
    }
    return {"samples": samples, "speaker": (spk_x, spk_r), "listener": (lst_x, lst_r), "truth": truth}


def draw_clip(config: SynthConfig, index: int) -> dict:
    """Clip `index` of the benchmark `config` describes, exactly as `generate_dataset` writes it."""
    split, listener = plan_splits(config)[index][1:]
    speakers, listeners = identities(config.seed, config.speaker)
    args = (config, index, clip_speaker(config.seed, index, speakers, split), listeners[listener])
    if config.speaker == "buzz":
        return generate_clip(*args)
    with speech.fresh_process_pool(1) as pool:
        return pool.submit(generate_clip, *args).result()


def _cues_and_frames(config: SynthConfig, index: int, speaker) -> tuple[int, list]:
    _, frames, timeline = _clip_timeline(config, index, speaker)
    return frames, timeline["cues"]


# Tags the streams of listener redraws. numpy's SeedSequence ignores trailing zeros ([s, i, 0, 0] seeds as
# [s, i], the clip's own stream), so redraws are seeded (seed, index, REDRAW_STREAM, draw seed, draw).
REDRAW_STREAM = 0x61707072


def redraw_rng(seed: int, index: int, draw_seed: int, draw: int) -> np.random.Generator:
    """The random stream of redraw `draw` (set `draw_seed`) of clip `index` of the benchmark of `seed`."""
    return np.random.default_rng([seed, index, REDRAW_STREAM, draw_seed, draw])


def redraw_motions(config: SynthConfig, index: int, listener: Listener, cues: list, frames: int, lag_frames: int,
                   draws: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(blendshapes T x 52, head T x 3) of `draws` fresh draws of clip `index`'s listener against the given
    cues: draw d from `redraw_rng(config.seed, index, seed, d)`."""
    return [listener_motion(redraw_rng(config.seed, index, seed, d), listener, cues, frames, config.fps,
                            lag_frames)[:2] for d in range(draws)]


def redraw_listener(config: SynthConfig, index: int, speaker, listener: Listener, draws: int,
                    seed: int = 0) -> np.ndarray:
    """Blendshapes (draws x T x 52) of clip `index`'s listener drawn anew `draws` times against the same
    speaker (timeline, cues, lag): samples of the listener's distribution given everything the speaker
    does, the clip's own listener motion being one more. Draw d uses `redraw_rng(config.seed, index, seed,
    d)`, as `appropriate.draw_listeners` does from a benchmark folder."""
    if config.speaker == "buzz":
        frames, cues = _cues_and_frames(config, index, speaker)
    else:
        with speech.fresh_process_pool(1) as pool:
            frames, cues = pool.submit(_cues_and_frames, config, index, speaker).result()
    return np.stack([x for x, _ in redraw_motions(config, index, listener, cues, frames, config.lag_frames,
                                                  draws, seed)])


def write_clip(folder: Path, clip: dict, config: SynthConfig) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    audio.save_wav(folder / "speaker.wav", clip["samples"], config.sample_rate_hz)
    save_motion_npz(folder / "speaker.npz", FaceMotion(*clip["speaker"], config.fps))
    save_motion_npz(folder / "listener.npz", FaceMotion(*clip["listener"], config.fps))
    write_json(clip["truth"], folder / "truth.json")


def summarize(truths: dict[str, list[dict]], config: SynthConfig) -> dict:
    """Clips, hours, blink rate and duration, cue and reaction counts, lag histogram (from the truth)."""
    all_t = [t for ts in truths.values() for t in ts]
    seconds = sum(t["duration_s"] for t in all_t)
    blinks = [b for t in all_t for b in t["blinks"]]
    lags: dict[str, int] = {}
    for t in all_t:
        for r in t["reactions"]:
            lags[str(r["lag_frames"])] = lags.get(str(r["lag_frames"]), 0) + 1
    count = lambda key: {k: sum(1 for t in all_t for e in t[key] if e["type"] == k)  # noqa: E731
                         for k in sorted({e["type"] for t in all_t for e in t[key]})}
    return {
        "clips": len(all_t), "hours": round(seconds / 3600.0, 4),
        "splits": {s: {"clips": len(ts), "hours": round(sum(t["duration_s"] for t in ts) / 3600.0, 4),
                       "listeners": sorted({t["listener_id"] for t in ts}),
                       "speakers": sorted({t["speaker_id"] for t in ts})} for s, ts in truths.items()},
        "blink_rate_bpm": round(60.0 * len(blinks) / seconds, 3),
        "blink_duration_ms": round(1000.0 * float(np.mean([b["duration_s"] for b in blinks])), 3) if blinks else None,
        "blinks_tied_to_pauses": sum(1 for b in blinks if b["tied_to_cue"] is not None),
        "cues": count("cues"), "reactions": count("reactions"),
        "lag_frames": config.lag_frames,
        "lag_histogram": {k: lags[k] for k in sorted(lags, key=int)},
    }


@contextlib.contextmanager
def _clip_maker(config: SynthConfig, workers: int):
    """A function from clip jobs to clips in order: in this process for the buzz speaker, in a fresh
    process per clip (at most 2 x workers ahead) for the speech speaker."""
    if config.speaker == "buzz":
        yield lambda jobs: (generate_clip(*job) for job in jobs)
        return
    pool = speech.fresh_process_pool(workers)

    def make(jobs):
        pending = collections.deque()
        for job in jobs:
            pending.append(pool.submit(generate_clip, *job))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()

    try:
        yield make
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def config_of(root: str | Path) -> SynthConfig:
    """The generator settings a benchmark folder was written with (version 1 folders had the buzz speaker)."""
    meta = json.loads((Path(root) / "dataset.json").read_text())
    generator = {k: v for k, v in meta["generator"].items() if k != "version"}
    generator.setdefault("speaker", "buzz")
    return SynthConfig(**{**generator, "duration_s": tuple(generator["duration_s"])})


def generate_dataset(config: SynthConfig, out_dir: str | Path, overwrite: bool = False, progress=None,
                     workers: int = 2) -> dict:
    """Write the whole benchmark to `out_dir` (atomically) and return dataset.json's content.

    `workers` processes synthesise the speech speaker's clips in parallel; the bytes do not depend on it.
    """
    if not FPS_RANGE[0] <= config.fps <= FPS_RANGE[1]:
        raise InputError(f"--fps must be between {FPS_RANGE[0]:g} and {FPS_RANGE[1]:g}, got {config.fps}")
    lo, hi = config.duration_s
    if not (CLIP_S_RANGE[0] <= lo <= hi <= CLIP_S_RANGE[1]):
        raise InputError(f"--duration-s must be MIN MAX with {CLIP_S_RANGE[0]:g} <= MIN <= MAX <= "
                         f"{CLIP_S_RANGE[1]:g}, got {lo} {hi}")
    if not 0 <= config.lag_frames <= 2 * config.fps:
        raise InputError(f"--lag-frames must be between 0 and {int(2 * config.fps)}, got {config.lag_frames}")
    if config.speaker not in SPEAKER_KINDS:
        raise InputError(f"--speaker must be one of {', '.join(SPEAKER_KINDS)}, got {config.speaker!r}")
    if config.speaker == "speech":
        speech.available()
    speakers, listeners = identities(config.seed, config.speaker)
    plan = plan_splits(config)
    truths: dict[str, list[dict]] = {"train": [], "test": [], "ood": []}
    splits: dict[str, list[str]] = {"train": [], "test": [], "ood": []}
    jobs = [(config, index, clip_speaker(config.seed, index, speakers, split), listeners[li])
            for index, (_, split, li) in enumerate(plan)]
    with output_folder(out_dir, overwrite=overwrite) as tmp, _clip_maker(config, workers) as make:
        for index, clip in enumerate(make(jobs)):
            clip_id, split, _ = plan[index]
            clip["truth"]["clip_id"] = clip_id
            write_clip(Path(tmp) / split / clip_id, clip, config)
            truths[split].append(clip["truth"])
            splits[split].append(clip_id)
            if progress:
                progress(index + 1, len(plan))
        meta = {
            "name": f"realm-sim synthetic dyadic benchmark ({config.speaker} speaker, seed {config.seed})",
            "format": "realm-sim-synth",
            "fps": config.fps, "preset": "robot", "sample_rate_hz": config.sample_rate_hz,
            "splits": splits,
            "generator": {"version": GENERATOR_VERSION, **asdict(config)},
            "speakers": [asdict(s) for s in speakers], "listeners": [asdict(x) for x in listeners],
            "summary": summarize(truths, config),
        }
        meta["generator"]["duration_s"] = list(config.duration_s)
        write_json(meta, Path(tmp) / "dataset.json")
    return meta


# --- the truth checked against the signals -------------------------------------------------------


def truth_agreement(root: str | Path, tolerance_frames: int = 1) -> dict:
    """How well every clip's truth.json agrees with its WAV and listener motion, read by the shared detectors.

    - pause onsets: share of truth `pause_onset` cues with an energy-detected pause onset
      (`detectors.speech_cues`) within +-`tolerance_frames`;
    - emphasis (speech speaker): share of emphasised words whose cue time lies inside the word's span
      from the synthesiser's events (after its stressed vowel's onset) and on a sounding frame of the WAV;
    - reactions, per type: share of answered cues followed by a reaction onset of that type's channel
      (REACTION_CHANNELS, `detectors.reaction_onsets`) at the reaction's stated lag, +-`tolerance_frames`.
    """
    from realm_sim import detectors
    from realm_sim.motion import load_motion_npz

    root = Path(root)
    pauses = [0, 0]
    emphasis = [0, 0]
    reactions: dict[str, list[int]] = {k: [0, 0] for k in REACTION_CHANNELS}
    clips = sorted(root.glob("*/*/truth.json"))
    if not clips:
        raise InputError(f"{root}: no */*/truth.json (not a synthetic benchmark)")
    for truth_path in clips:
        truth = json.loads(truth_path.read_text())
        listener = load_motion_npz(truth_path.parent / "listener.npz")
        samples, sr = audio.load_wav(truth_path.parent / "speaker.wav")
        found = detectors.speech_cues(samples, sr, listener.fps, listener.frames)["pause_onset"]
        for cue in truth["cues"]:
            if cue["type"] == "pause_onset":
                pauses[0] += bool(len(found) and np.min(np.abs(found - cue["frame"])) <= tolerance_frames)
                pauses[1] += 1
        if "emphasised_words" in truth:
            sounding = detectors.sounding_frames(samples, sr, listener.fps, listener.frames)
            for word in truth["emphasised_words"]:
                t = word["frame"] / listener.fps
                emphasis[0] += bool(word["stress_s"] <= t < word["end_s"] and sounding[word["frame"]])
                emphasis[1] += 1
        onsets = {kind: detectors.reaction_onsets(getattr(listener, block)[:, column])
                  for kind, (block, column, _) in REACTION_CHANNELS.items()}
        for r in truth["reactions"]:
            cue = truth["cues"][r["cue"]]["frame"]
            o = onsets[r["type"]]
            reactions[r["type"]][0] += bool(np.any(np.abs(o - (cue + r["lag_frames"])) <= tolerance_frames))
            reactions[r["type"]][1] += 1
    share = lambda hit_total: (hit_total[0] / hit_total[1]) if hit_total[1] else None  # noqa: E731
    return {"clips": len(clips), "tolerance_frames": tolerance_frames,
            "pause_onsets": {"cues": pauses[1], "recovered": share(pauses)},
            "emphasis": {"words": emphasis[1], "inside_word": share(emphasis)},
            "reactions": {k: {"answered_cues": v[1], "onset_at_lag": share(v)} for k, v in reactions.items()}}
