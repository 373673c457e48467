"""Speech from espeak-ng driven by SSML, with the sample position of every mark and word.

The synthesiser is libespeak-ng and its voice data as shipped by the `espeakng-loader` wheel, called
through ctypes in synchronous mode: the audio arrives through a callback together with the events,
each carrying the sample index (at the synthesiser's 22,050 Hz) where it happens. Marks
(`<mark name="..."/>`) and word starts are therefore exact, not detected from the audio afterwards.

espeak-ng keeps state between utterances (waveform phase, pitch flutter) that no call resets, so
the same SSML gives the same samples only in the same sequence from a fresh process:
`fresh_process_pool` runs each task in a process of its own for that reason.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import xml.etree.ElementTree as ElementTree
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from realm_sim.errors import InputError

INSTALL_HINT = "pip install espeakng-loader (a dependency of realm-sim: pip install -e . installs it)"
_EVENT_WORD, _EVENT_MARK, _EVENT_PHONEME, _EVENT_END_OF_LIST = 1, 3, 7, 0
_RATE, _VOLUME, _PITCH, _RANGE, _WORDGAP = 1, 2, 3, 4, 7  # espeak_PARAMETER
_SYNCHRONOUS = 2  # AUDIO_OUTPUT_SYNCHRONOUS
_CHARS_UTF8, _SSML = 0x1, 0x10
RATE_WPM_RANGE, PITCH_RANGE, PITCH_SPAN_RANGE = (80, 450), (0, 99), (0, 99)


@dataclass(frozen=True)
class Voice:
    """An espeak-ng voice: language (`en-us`, `en-gb-scotland`, ...), variant (`f3`, `m1`, ...), prosody."""

    language: str
    variant: str = ""  # none: the language's own voice
    rate_wpm: int = 175
    pitch: int = 50  # espeak-ng's base pitch, 0..99
    pitch_range: int = 50  # its pitch range, 0..99

    @property
    def name(self) -> str:
        return f"{self.language}+{self.variant}" if self.variant else self.language

    @classmethod
    def parse(cls, name: str, **prosody) -> "Voice":
        """`en-us`, `en-us+f3`: espeak-ng's language[+variant] names."""
        language, _, variant = name.partition("+")
        return cls(language, variant, **prosody)


@dataclass
class Utterance:
    """Synthesised audio (float32 in [-1, 1]) with the sample index of each mark, word and phoneme start.

    Phonemes are espeak-ng's mnemonics; a leading ' marks primary stress (`'aI@`), `_` a pause.
    """

    samples: np.ndarray
    sample_rate_hz: int
    marks: dict[str, int]
    word_starts: list[int]
    phonemes: list[tuple[int, str]]


class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):  # espeak_EVENT in speak_lib.h
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


class _Engine:
    """The loaded library, initialised once per process, collecting one utterance at a time."""

    def __init__(self):
        try:
            import espeakng_loader
            self.data_dir = Path(espeakng_loader.get_data_path())
            self.lib = ctypes.CDLL(espeakng_loader.get_library_path())
        except (ImportError, OSError, RuntimeError) as err:
            raise InputError(f"espeak-ng is not installed ({err}): {INSTALL_HINT}") from None
        self.lib.espeak_ng_SetRandSeed.argtypes = [ctypes.c_long]
        self.lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int,
                                          ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
        self.sample_rate_hz = self.lib.espeak_Initialize(_SYNCHRONOUS, 0, str(self.data_dir).encode(), 0)
        if self.sample_rate_hz <= 0:
            raise InputError(f"espeak-ng could not start with its data in {self.data_dir}: {INSTALL_HINT}")
        self.chunks: list[np.ndarray] = []
        self.events: list[tuple[int, int, str | None]] = []
        self._callback = _CALLBACK(self._collect)  # kept referenced: the library holds the pointer
        self.lib.espeak_SetSynthCallback(self._callback)
        self.lib.espeak_ng_SetPhonemeEvents(1, 0)  # espeak mnemonics, not IPA

    def _collect(self, wav, n, events) -> int:
        if n > 0:
            self.chunks.append(np.ctypeslib.as_array(wav, (n,)).copy())
        i = 0
        while events[i].type != _EVENT_END_OF_LIST:
            e = events[i]
            if e.type == _EVENT_MARK:
                self.events.append((e.type, e.sample, e.id.name.decode()))
            elif e.type == _EVENT_PHONEME:
                self.events.append((e.type, e.sample, e.id.string.decode("utf-8", errors="replace")))
            elif e.type == _EVENT_WORD:
                self.events.append((e.type, e.sample, None))
            i += 1
        return 0

    def check_voice(self, voice: Voice) -> None:
        variants = self.data_dir / "voices" / "!v"
        if ((voice.variant and not (variants / voice.variant).is_file())
                or self.lib.espeak_SetVoiceByName(voice.name.encode()) != 0):
            raise InputError(f"voice {voice.name!r} is not installed in espeak-ng (languages: "
                             f"{self.data_dir / 'lang'}, variants: {variants})")
        for name, value, (lo, hi) in (("rate_wpm", voice.rate_wpm, RATE_WPM_RANGE),
                                      ("pitch", voice.pitch, PITCH_RANGE),
                                      ("pitch_range", voice.pitch_range, PITCH_SPAN_RANGE)):
            if not lo <= value <= hi:
                raise InputError(f"voice {voice.name!r}: {name} must be {lo} to {hi}, got {value}")

    def speak(self, ssml: str, voice: Voice, seed: int) -> tuple[np.ndarray, list]:
        self.check_voice(voice)
        for parameter, value in ((_RATE, voice.rate_wpm), (_VOLUME, 100), (_PITCH, voice.pitch),
                                 (_RANGE, voice.pitch_range), (_WORDGAP, 0)):  # every one, each time: they persist
            self.lib.espeak_SetParameter(parameter, int(value), 0)
        self.lib.espeak_ng_SetRandSeed(int(seed))
        self.chunks, self.events = [], []
        text = ssml.encode("utf-8")
        status = self.lib.espeak_Synth(text, len(text) + 1, 0, 1, 0, _CHARS_UTF8 | _SSML, None, None)
        self.lib.espeak_Synchronize()
        if status != 0:
            raise InputError(f"espeak-ng refused the SSML (status {status}): {ssml[:80]!r}")
        samples = np.concatenate(self.chunks) if self.chunks else np.zeros(0, np.int16)
        return samples, self.events


@lru_cache(maxsize=1)
def _engine() -> _Engine:
    return _Engine()


def check_ssml(ssml: str, label: str = "SSML") -> None:
    """Refuse SSML that is not well-formed XML with a <speak> root (espeak-ng would read it silently)."""
    try:
        root = ElementTree.fromstring(ssml)
    except ElementTree.ParseError as err:
        raise InputError(f"{label}: not well-formed SSML ({err})") from None
    if root.tag != "speak":
        raise InputError(f"{label}: the SSML's root element must be <speak>, got <{root.tag}>")


def speak(ssml: str, voice: Voice, seed: int = 0, label: str = "SSML") -> Utterance:
    """Synthesise `ssml` with `voice`; `label` names the text in errors. Raises InputError on bad input."""
    check_ssml(ssml, label)
    engine = _engine()
    raw, events = engine.speak(ssml, voice, seed)
    if raw.size == 0 or not np.any(raw):
        raise InputError(f"{label}: the text produced no audio: {ssml[:80]!r}")
    marks = {name: int(sample) for kind, sample, name in events if kind == _EVENT_MARK}
    words = [int(sample) for kind, sample, _ in events if kind == _EVENT_WORD]
    phonemes = [(int(sample), name) for kind, sample, name in events if kind == _EVENT_PHONEME]
    return Utterance(raw.astype(np.float32) / 32768.0, engine.sample_rate_hz, marks, words, phonemes)


def available() -> None:
    """Raise InputError with the install hint when the synthesiser cannot be loaded."""
    _engine()


def fresh_process_pool(workers: int) -> ProcessPoolExecutor:
    """Workers that each run one task in a new process (forkserver), so espeak-ng starts from its initial state.

    The fork server imports the benchmark generator once (`realm_sim._forkserver`), and every worker
    is forked from it before the synthesiser is ever loaded.
    """
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["realm_sim._forkserver"])
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, max_tasks_per_child=1)
