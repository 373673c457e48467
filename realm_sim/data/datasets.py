"""Listener-motion data sets behind one interface: the synthetic benchmark, ViCo and L2L, plus normalisation and
windows.

`open_dataset(root)` detects the layout (docs/design.md, "Data set on disk"; docs/data.md):
- synthetic (robot preset): `dataset.json` and `<split>/<clip>/{speaker.wav, speaker.npz, listener.npz}`;
- ViCo: `RLD_data.csv` (audio, speaker, listener, data_split), per clip Deep3DFaceRecon coefficients
  `recons/<audio>.{speaker,listener}.{npy,mat}` (T x 257), audio `audios/<audio>.wav`, optional
  wav2vec2 features `wav2vec/<audio>.npy` (T x 768);
- L2L: `[data/]<identity>/{train,test}/p{0,1}_{list_faces,speak_faces,speak_audio,speak_files}_clean_deca.npy`.
Every per-clip file is checked when the data set is opened, so a missing one is named at once.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from realm_sim import audio
from realm_sim.atomic import load_npz, save_npz
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion, load_motion_npz

SYNTH_FILES = ("speaker.wav", "speaker.npz", "listener.npz")
VICO_INDEX = "RLD_data.csv"
VICO_COLUMNS = ("audio", "speaker", "listener", "data_split")
VICO_SPLITS = ("train", "test", "ood")
VICO_EXP, VICO_ANGLE, VICO_TRANS = slice(80, 144), slice(224, 227), slice(254, 257)
VICO_COEFFS = 257
VICO_FPS = 30.0
L2L_IDENTITIES = ("conan", "devi2", "fallon", "kimmel", "stephen", "trevor")
L2L_SPLITS = ("train", "test")
L2L_KINDS = ("list_faces", "speak_faces", "speak_audio", "speak_files")
L2L_FPS = 30.0
L2L_WINDOW, L2L_FACE_DIM, L2L_MEL_STEPS, L2L_MEL_BINS = 64, 184, 256, 128
L2L_EXP, L2L_POSE = slice(0, 50), slice(50, 56)


@dataclass
class Clip:
    """One dyadic sample: speaker features and motion, listener motion, identities (all T frames at fps)."""

    clip_id: str
    split: str
    speaker_features: np.ndarray  # T x F float32
    speaker_motion: FaceMotion
    listener_motion: FaceMotion
    listener_id: str
    speaker_id: str
    fps: float
    audio_path: Path | None = None
    truth: dict | None = None  # the synthetic benchmark's truth.json (cues, reactions, blinks); None for recorded data

    @property
    def frames(self) -> int:
        return self.listener_motion.frames


def motion_matrix(m: FaceMotion) -> np.ndarray:
    """Expression and pose side by side (T x (d_x + d_r), float32): the layout windows and NormStats use."""
    return np.concatenate([m.expression, m.pose], axis=1).astype(np.float32)


@dataclass
class ListenerDataset:
    """A data set on disk: `clips(split)` reads (and caches) the clips of one split."""

    root: Path
    layout: str  # synthetic | vico | l2l
    preset: str  # robot | vico | l2l
    fps: float
    splits: tuple[str, ...]
    name: str
    _index: dict = field(default_factory=dict, repr=False)  # split -> list of per-clip loaders' args
    _loader: object = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)
    _options: dict = field(default_factory=dict, repr=False)  # speaker-feature choice

    def clips(self, split: str) -> list[Clip]:
        if split not in self.splits:
            raise InputError(f"{self.root}: no split '{split}' (splits: {', '.join(self.splits)})")
        if split not in self._cache:
            self._cache[split] = [self._loader(self, split, entry) for entry in self._index[split]]
        return self._cache[split]

    def clip(self, split: str, clip_id: str) -> Clip:
        """One clip of a split, read alone (or taken from the split's cache when it was read whole)."""
        ids = self.clip_ids(split)
        if clip_id not in ids:
            raise InputError(f"{self.root}: split '{split}' has no clip '{clip_id}'")
        if split in self._cache:
            return self._cache[split][ids.index(clip_id)]
        return self._loader(self, split, self._index[split][ids.index(clip_id)])

    def clip_ids(self, split: str) -> list[str]:
        if split not in self.splits:
            raise InputError(f"{self.root}: no split '{split}' (splits: {', '.join(self.splits)})")
        return [e["clip_id"] for e in self._index[split]]

    def describe(self) -> dict:
        return {"root": str(self.root), "layout": self.layout, "preset": self.preset, "fps": self.fps,
                "name": self.name, "splits": {s: len(self._index[s]) for s in self.splits}}


def open_dataset(root: str | os.PathLike, features: str = "auto", wav2vec_model_dir: str | None = None
                 ) -> ListenerDataset:
    """Open a synthetic, ViCo or L2L folder; anything else is refused saying which layouts are expected.

    `features` picks the speaker features: "logmel" (80 log-mel + log energy from the WAV),
    "wav2vec2" (from `wav2vec_model_dir`, or ViCo's stored `wav2vec/<audio>.npy`), or "auto"
    (ViCo's stored wav2vec2 features when present, else log-mel; L2L always uses its stored mels).
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: data set folder not found")
    if features not in ("auto", "logmel", "wav2vec2"):
        raise InputError(f"features must be auto, logmel or wav2vec2, got {features!r}")
    if features == "wav2vec2" and wav2vec_model_dir is None and not (root / VICO_INDEX).is_file():
        raise InputError("features=wav2vec2 needs a model folder (wav2vec_model_dir)")
    options = {"features": features, "wav2vec_model_dir": wav2vec_model_dir}
    if (root / "dataset.json").is_file():
        return _open_synthetic(root, options)
    if (root / VICO_INDEX).is_file():
        return _open_vico(root, options)
    l2l_root = root / "data" if (root / "data").is_dir() and _l2l_identities(root / "data") else root
    if _l2l_identities(l2l_root):
        return _open_l2l(l2l_root)
    raise InputError(
        f"{root}: not a listener data set; expected one of: dataset.json with <split>/<clip>/"
        f"{{{','.join(SYNTH_FILES)}}} (synthetic), {VICO_INDEX} (ViCo), or "
        f"[data/]<identity>/{{train,test}}/p0_list_faces_clean_deca.npy (L2L)")


# --- speaker features from audio ------------------------------------------------------------------

def _speaker_features(wav: Path, frames: int, fps: float, options: dict, stored: Path | None = None) -> np.ndarray:
    if stored is not None and options["features"] in ("auto", "wav2vec2") and stored.is_file():
        feats = np.load(stored, allow_pickle=False).astype(np.float32)
        if feats.ndim != 2:
            raise InputError(f"{stored}: features must be T x F, got shape {feats.shape}")
        return _fit_frames(feats, frames, stored)
    samples, sr = audio.load_wav(wav)
    audio_frames = audio.frames_for_samples(len(samples), sr, fps)
    if audio_frames < frames - 2:  # longer audio is cut to the motion; shorter would be silence made up
        raise InputError(f"{wav}: {audio_frames} frames of audio but the motion has {frames}")
    if options["features"] == "wav2vec2":
        return audio.wav2vec2_features(samples, sr, fps, options["wav2vec_model_dir"], frames=frames)
    return audio.audio_features(samples, sr, fps, frames=frames)


def _fit_frames(feats: np.ndarray, frames: int, source: Path) -> np.ndarray:
    """Stored per-frame features may differ from the motion by a frame or two (rounding): pad or trim."""
    if abs(len(feats) - frames) > 2:
        raise InputError(f"{source}: {len(feats)} feature frames but the motion has {frames}")
    if len(feats) < frames:
        feats = np.concatenate([feats, np.repeat(feats[-1:], frames - len(feats), axis=0)])
    return feats[:frames]


# --- synthetic layout ---------------------------------------------------------------------------

def _open_synthetic(root: Path, options: dict) -> ListenerDataset:
    meta_path = root / "dataset.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{meta_path}: not readable JSON ({err})") from None
    for key in ("fps", "preset", "splits"):
        if key not in meta:
            raise InputError(f"{meta_path}: missing field '{key}'")
    if not isinstance(meta["splits"], dict) or not meta["splits"]:
        raise InputError(f"{meta_path}: 'splits' must map split names to lists of clip ids")
    fps = meta["fps"]
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"{meta_path}: 'fps' must be a positive number, got {fps!r}")
    if meta["preset"] != "robot":  # the synthetic benchmark is the robot preset's
        raise InputError(f"{meta_path}: 'preset' must be 'robot' for a synthetic data set, got {meta['preset']!r}")
    index = {}
    for split, clip_ids in meta["splits"].items():
        if not isinstance(clip_ids, list) or not all(isinstance(c, str) and c for c in clip_ids):
            raise InputError(f"{meta_path}: split '{split}' must be a list of clip ids (strings)")
        if not clip_ids:
            raise InputError(f"{meta_path}: split '{split}' has no clips")
        entries = []
        for clip_id in clip_ids:
            folder = root / split / clip_id
            for name in SYNTH_FILES:
                if not (folder / name).is_file():
                    raise InputError(f"{folder / name}: missing (clip '{clip_id}' of split '{split}')")
            entries.append({"clip_id": clip_id, "folder": folder})
        index[split] = entries
    return ListenerDataset(root, "synthetic", "robot", float(fps), tuple(meta["splits"]),
                           str(meta.get("name", root.name)), index, _load_synthetic_clip, _options=options)


def _load_synthetic_clip(ds: ListenerDataset, split: str, entry: dict) -> Clip:
    folder = entry["folder"]
    listener = load_motion_npz(folder / "listener.npz")
    speaker = load_motion_npz(folder / "speaker.npz")
    for name, m in (("listener.npz", listener), ("speaker.npz", speaker)):
        if abs(m.fps - ds.fps) > 1e-9:
            raise InputError(f"{folder / name}: fps {m.fps} but the data set's is {ds.fps}")
    if speaker.frames != listener.frames:
        raise InputError(f"{folder / 'speaker.npz'}: {speaker.frames} frames but listener.npz has {listener.frames}")
    truth_path = folder / "truth.json"
    truth = None
    if truth_path.is_file():
        try:
            truth = json.loads(truth_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            raise InputError(f"{truth_path}: not a readable JSON file ({str(err).splitlines()[0][:80]})") from None
        if not isinstance(truth, dict):
            raise InputError(f"{truth_path}: expected a JSON object of events")
    ids = truth or {}
    feats = _speaker_features(folder / "speaker.wav", listener.frames, ds.fps, ds._options)
    return Clip(entry["clip_id"], split, feats, speaker, listener, str(ids.get("listener_id", "unknown")),
                str(ids.get("speaker_id", "unknown")), ds.fps, folder / "speaker.wav", truth)


# --- ViCo ---------------------------------------------------------------------------------------

def _open_vico(root: Path, options: dict) -> ListenerDataset:
    index_path = root / VICO_INDEX
    with open(index_path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in VICO_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"{index_path}: missing column(s) {', '.join(missing)} "
                             f"(expected {', '.join(VICO_COLUMNS)})")
        rows = list(reader)
    index: dict[str, list] = {s: [] for s in VICO_SPLITS}
    for line, row in enumerate(rows, start=2):
        split = row["data_split"].strip()
        if split not in index:
            raise InputError(f"{index_path}: line {line}: data_split '{split}' is not one of {', '.join(VICO_SPLITS)}")
        stem = Path(row["audio"].strip()).stem
        entry = {"clip_id": stem, "speaker_id": row["speaker"].strip(), "listener_id": row["listener"].strip(),
                 "wav": root / "audios" / f"{stem}.wav", "stored": root / "wav2vec" / f"{stem}.npy"}
        for role in ("speaker", "listener"):
            found = [p for p in (root / "recons" / f"{stem}.{role}.npy", root / "recons" / f"{stem}.{role}.mat")
                     if p.is_file()]
            if not found:
                raise InputError(f"{root / 'recons' / f'{stem}.{role}.npy'}: missing (or .mat; clip '{stem}', "
                                 f"{VICO_INDEX} line {line})")
            entry[role] = found[0]
        if not entry["wav"].is_file() and not (options["features"] != "logmel" and entry["stored"].is_file()):
            raise InputError(f"{entry['wav']}: missing (clip '{stem}', {VICO_INDEX} line {line})")
        index[split].append(entry)
    splits = tuple(s for s in VICO_SPLITS if index[s])
    if "train" not in splits:
        raise InputError(f"{index_path}: split 'train' has no clips")
    return ListenerDataset(root, "vico", "vico", VICO_FPS, splits, "ViCo", {s: index[s] for s in splits},
                           _load_vico_clip, _options=options)


def _vico_coefficients(path: Path) -> np.ndarray:
    if path.suffix == ".mat":
        import scipy.io
        try:
            coeff = scipy.io.loadmat(path)["coeff"]
        except Exception as err:
            raise InputError(f"{path}: not a Deep3DFaceRecon .mat with 'coeff' ({err})") from None
    else:
        try:
            coeff = np.load(path, allow_pickle=False)
        except Exception as err:
            raise InputError(f"{path}: not a readable .npy ({err})") from None
    coeff = np.asarray(coeff, dtype=np.float64)
    if coeff.ndim != 2 or coeff.shape[1] != VICO_COEFFS or coeff.shape[0] < 1:
        raise InputError(f"{path}: coefficients must be T x {VICO_COEFFS}, got shape {coeff.shape}")
    return coeff


def _vico_motion(coeff: np.ndarray) -> FaceMotion:
    pose = np.concatenate([coeff[:, VICO_ANGLE], coeff[:, VICO_TRANS]], axis=1)
    return FaceMotion(coeff[:, VICO_EXP], pose, VICO_FPS, names=tuple(f"exp{i}" for i in range(64)))


def _load_vico_clip(ds: ListenerDataset, split: str, entry: dict) -> Clip:
    listener = _vico_motion(_vico_coefficients(entry["listener"]))
    speaker = _vico_motion(_vico_coefficients(entry["speaker"]))
    if speaker.frames != listener.frames:
        raise InputError(f"{entry['speaker']}: {speaker.frames} frames but {entry['listener'].name} "
                         f"has {listener.frames}")
    feats = _speaker_features(entry["wav"], listener.frames, ds.fps, ds._options, stored=entry["stored"])
    return Clip(entry["clip_id"], split, feats, speaker, listener, entry["listener_id"], entry["speaker_id"],
                ds.fps, entry["wav"] if entry["wav"].is_file() else None)


# --- L2L ----------------------------------------------------------------------------------------

def _l2l_listener_prefix(identity: str) -> str:
    return "p1" if identity == "fallon" else "p0"


def _l2l_identities(root: Path) -> list[str]:
    """Identity folders holding an L2L split folder (any name, not only the six published ones)."""
    if not root.is_dir():
        return []
    return sorted(d.name for d in root.iterdir()
                  if d.is_dir() and any((d / s).is_dir() and any((d / s).glob("p[01]_*_clean_deca.npy"))
                                        for s in L2L_SPLITS))


def _open_l2l(root: Path) -> ListenerDataset:
    index: dict[str, list] = {s: [] for s in L2L_SPLITS}
    for identity in _l2l_identities(root):
        p = _l2l_listener_prefix(identity)
        for split in L2L_SPLITS:
            folder = root / identity / split
            if not folder.is_dir():
                continue
            arrays = {}
            for kind in L2L_KINDS:
                path = folder / f"{p}_{kind}_clean_deca.npy"
                if not path.is_file():
                    raise InputError(f"{path}: missing (L2L identity '{identity}', split '{split}')")
                try:
                    arrays[kind] = np.load(path, mmap_mode="r", allow_pickle=False)
                except Exception as err:
                    raise InputError(f"{path}: not a readable .npy ({err})") from None
            _check_l2l_shapes(folder, p, arrays)
            for i in range(arrays["list_faces"].shape[0]):
                index[split].append({"clip_id": f"{identity}/{split}/{i:05d}", "identity": identity,
                                     "arrays": arrays, "i": i})
    for split in L2L_SPLITS:
        if not index[split]:
            raise InputError(f"{root}: L2L split '{split}' has no clips (no <identity>/{split}/ windows)")
    return ListenerDataset(root, "l2l", "l2l", L2L_FPS, L2L_SPLITS, "L2L", index, _load_l2l_clip)


def _check_l2l_shapes(folder: Path, p: str, arrays: dict) -> None:
    n = arrays["list_faces"].shape[0]
    expected = {"list_faces": (n, L2L_WINDOW, L2L_FACE_DIM), "speak_faces": (n, L2L_WINDOW, L2L_FACE_DIM),
                "speak_audio": (n, L2L_MEL_STEPS, L2L_MEL_BINS), "speak_files": (n, L2L_WINDOW, 3)}
    for kind, shape in expected.items():
        if arrays[kind].shape != shape:
            raise InputError(f"{folder / f'{p}_{kind}_clean_deca.npy'}: shape {arrays[kind].shape}, expected "
                             f"{shape} (N windows x ...)")


def _l2l_motion(faces: np.ndarray) -> FaceMotion:
    faces = np.asarray(faces, dtype=np.float64)
    return FaceMotion(faces[:, L2L_EXP], faces[:, L2L_POSE], L2L_FPS, names=tuple(f"exp{i}" for i in range(50)))


def _load_l2l_clip(ds: ListenerDataset, split: str, entry: dict) -> Clip:
    a, i = entry["arrays"], entry["i"]
    mel = np.asarray(a["speak_audio"][i], dtype=np.float32)  # 256 x 128: 4 mel steps per video frame
    feats = mel.reshape(L2L_WINDOW, (L2L_MEL_STEPS // L2L_WINDOW) * L2L_MEL_BINS)
    video_id = int(np.asarray(a["speak_files"][i])[0, 0])
    return Clip(entry["clip_id"], split, feats, _l2l_motion(a["speak_faces"][i]), _l2l_motion(a["list_faces"][i]),
                entry["identity"], f"{entry['identity']}-video{video_id}", ds.fps, None)


# --- normalisation and windows ------------------------------------------------------------------

@dataclass
class NormStats:
    """Per-feature mean and std of speaker features and of motion (expression then pose), from training clips.

    Motion statistics pool the listener's frames (the target) and are applied to speaker motion too;
    a feature whose std is below 1e-6 (a constant blendshape) gets std 1.
    """

    audio_mean: np.ndarray
    audio_std: np.ndarray
    motion_mean: np.ndarray
    motion_std: np.ndarray

    @classmethod
    def fit(cls, clips: list[Clip]) -> "NormStats":
        if not clips:
            raise InputError("NormStats.fit: no clips (fit on the training split)")
        feats = np.concatenate([c.speaker_features for c in clips]).astype(np.float64)
        motion = np.concatenate([motion_matrix(c.listener_motion) for c in clips]).astype(np.float64)
        floor = lambda s: np.where(s < 1e-6, 1.0, s).astype(np.float32)  # noqa: E731
        return cls(feats.mean(0).astype(np.float32), floor(feats.std(0)),
                   motion.mean(0).astype(np.float32), floor(motion.std(0)))

    def normalize_audio(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.audio_mean) / self.audio_std).astype(np.float32)

    def normalize_motion(self, m: np.ndarray) -> np.ndarray:
        return ((m - self.motion_mean) / self.motion_std).astype(np.float32)

    def denormalize_motion(self, z: np.ndarray) -> np.ndarray:
        return (z * self.motion_std + self.motion_mean).astype(np.float32)

    def save(self, path: str | os.PathLike) -> None:
        save_npz(path, {"audio_mean": self.audio_mean, "audio_std": self.audio_std,
                                      "motion_mean": self.motion_mean, "motion_std": self.motion_std})

    @classmethod
    def load(cls, path: str | os.PathLike) -> "NormStats":
        path = Path(path)
        stored = load_npz(path)
        missing = [k for k in ("audio_mean", "audio_std", "motion_mean", "motion_std") if k not in stored]
        if missing:
            raise InputError(f"{path}: missing array '{missing[0]}'")
        arrays = {k: stored[k].astype(np.float32) for k in ("audio_mean", "audio_std", "motion_mean", "motion_std")}
        for k in ("audio_std", "motion_std"):
            if np.any(arrays[k] <= 0) or not np.all(np.isfinite(arrays[k])):
                raise InputError(f"{path}: '{k}' must be positive and finite")
        return cls(**arrays)


def windows(clips: list[Clip], length: int, stride: int, norm: NormStats | None = None) -> dict[str, np.ndarray]:
    """Training windows of `length` frames every `stride` frames (a clip shorter than `length` gives none).

    Returns stacked float32 arrays `speaker_features` (N x L x F), `speaker_motion` and `listener_motion`
    (N x L x (d_x + d_r), expression then pose), normalised when `norm` is given, and `clip_index`,
    `start_frame` (N, int64) pointing back into `clips`.
    """
    if length < 1 or stride < 1:
        raise InputError(f"window length and stride must be >= 1, got {length} and {stride}")
    out: dict[str, list] = {"speaker_features": [], "speaker_motion": [], "listener_motion": [],
                            "clip_index": [], "start_frame": []}
    for ci, clip in enumerate(clips):
        feats, spk, lst = clip.speaker_features, motion_matrix(clip.speaker_motion), motion_matrix(clip.listener_motion)
        if norm is not None:
            feats, spk, lst = norm.normalize_audio(feats), norm.normalize_motion(spk), norm.normalize_motion(lst)
        for s in range(0, clip.frames - length + 1, stride):
            out["speaker_features"].append(feats[s:s + length])
            out["speaker_motion"].append(spk[s:s + length])
            out["listener_motion"].append(lst[s:s + length])
            out["clip_index"].append(ci)
            out["start_frame"].append(s)
    if not out["clip_index"]:
        raise InputError(f"no clip is at least {length} frames long: no windows")
    return {k: np.asarray(v, dtype=np.int64 if k in ("clip_index", "start_frame") else np.float32)
            for k, v in out.items()}
