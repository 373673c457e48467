"""The blinded user-study kit: side-by-side clip videos under neutral labels, a ratings sheet, the analysis.

Protocol (REALM appendix "Subjective User Study Details"): each rater watches side-by-side videos of
the robot face driven by several methods, in a random order under neutral labels (A, B, C, ...), and
rates every panel on four 1-5 criteria. `make_study` writes the rater folder (videos, a rating page,
an empty ratings sheet, instructions) and, apart from it, the answer key; `analyze` unblinds filled-in
sheets with the key and reports mean opinion scores per method and criterion, with a Wilcoxon
signed-rank test of the best method on each criterion against every other method, paired by (rater, clip).
Attention checks (the paper embeds them too): extra clips whose video asks, from its middle on, for one
given score on every panel; a rater who gives any other score there is left out of the analysis.
"""

from __future__ import annotations

import csv
import hashlib
import importlib.resources
import itertools
import json
import os
import string
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from realm_sim.atomic import atomic_path, output_folder, refuse_overwriting_inputs, write_json
from realm_sim.errors import InputError

CRITERIA = ("naturalness", "synchrony", "appropriateness", "preference")
SHEET_COLUMNS = ("rater", "clip", "panel") + CRITERIA
SCORE_MIN, SCORE_MAX = 1, 5
KEY_FORMAT = "realm-sim study key v1"
TRUTH = "ground_truth"  # the method name of the data set's own listener motion (--truth)
VIDEOS_DIR = "videos"
SHEET_FILE = "ratings.csv"
INSTRUCTIONS_FILE = "instructions.md"
PAGE_FILE = "index.html"
PAGE_SHEET_PREFIX = "ratings_"  # the page saves ratings_<rater id>.csv
SCALE_WORDS = ("strongly disagree / poor", "strongly agree / excellent")  # what SCORE_MIN and SCORE_MAX mean

# Criterion definitions given to raters (the paper's appendix, in our words).
CRITERION_TEXT = {
    "naturalness": "How lifelike the robot's movement is: no robotic stiffness, mechanical jitter or "
                   "frozen, over-smoothed motion.",
    "synchrony": "How well the listener's reactions line up in time with the speaker's voice "
                 "(pauses, emphasis, laughter).",
    "appropriateness": "Whether the reactions (smiles, nods, blinks) fit what is being said, rather "
                       "than looking random.",
    "preference": "Overall, how much you would like to talk face to face with this robot.",
}


def panel_labels(n: int) -> list[str]:
    """Neutral panel labels: A, B, ..., Z, AA, AB, ..."""
    letters = string.ascii_uppercase
    labels = []
    for i in range(n):
        label, k = "", i
        while True:
            label = letters[k % 26] + label
            k = k // 26 - 1
            if k < 0:
                break
        labels.append(label)
    return labels


def assign_panels(methods: list[str], clip_ids: list[str], rng: np.random.Generator) -> dict[str, dict[str, str]]:
    """Per clip, an independent random order of the methods: clip -> {panel label: method}."""
    labels = panel_labels(len(methods))
    return {clip: dict(zip(labels, (methods[i] for i in rng.permutation(len(methods))))) for clip in clip_ids}


def write_sheet(path: str | os.PathLike, key_clips: dict) -> None:
    """The empty ratings sheet: one row per clip and panel, rater and scores left blank."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(SHEET_COLUMNS)
            for clip, entry in key_clips.items():
                for panel in entry["panels"]:
                    writer.writerow(["", clip, panel] + [""] * len(CRITERIA))


def attention_clips(key: dict) -> tuple[str, ...]:
    """The key's attention-check clips."""
    return tuple(c for c, entry in key["clips"].items() if entry.get("attention") is not None)


def attention_notice(score: int) -> str:
    """The caption an attention-check video shows from its middle on."""
    return f"Attention check: rate every panel of this clip {score} on every criterion"


def rater_guide(key_clips: dict) -> list[str]:
    """The instructions both the page and instructions.md give, one paragraph per item."""
    n_panels = len(next(iter(key_clips.values()))["panels"])
    guide = [f"Each video shows {n_panels} robot faces side by side, labelled "
             f"{', '.join(panel_labels(n_panels))}, listening to the same speaker (turn the sound on). "
             "The labels say nothing about how each face was driven, and the order changes from video to video.",
             f"Rate each panel of each clip on every criterion below, from {SCORE_MIN} ({SCALE_WORDS[0]}) to "
             f"{SCORE_MAX} ({SCALE_WORDS[1]})."]
    if any("attention" in entry for entry in key_clips.values()):
        guide.append("Watch every video to the end: some show a line under the faces, partway through, asking "
                     "for a particular score. Please do as it says for that clip.")
    return guide


def write_instructions(path: str | os.PathLike, key_clips: dict) -> None:
    """Instructions for raters: open the page (or fill the sheet), what to watch, what each criterion means."""
    lines = ["# Listener-robot study: instructions for raters", ""]
    for paragraph in rater_guide(key_clips):
        lines += [paragraph, ""]
    lines += [f"- **{name}**: {CRITERION_TEXT[name]}" for name in CRITERIA]
    lines += ["",
              f"Open `{PAGE_FILE}` in a web browser (no internet needed): it shows each clip, takes your "
              f"scores and saves them as `{PAGE_SHEET_PREFIX}<your id>.csv` to send back. Without a browser, "
              f"watch the videos in `{VIDEOS_DIR}/` and fill in `{SHEET_FILE}`, with your rater id in the "
              "`rater` column of every row and whole numbers as scores.",
              "", "Clips: " + ", ".join(f"`{VIDEOS_DIR}/{c}.mp4`" for c in key_clips), ""]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))


def page_data(key_clips: dict, study_id: str) -> dict:
    """What the rating page shows: the guide, the criteria and per clip its video and panel labels.

    Nothing of the key beyond that: no method, source clip or attention-check score.
    """
    return {"id": study_id, "guide": rater_guide(key_clips),
            "criteria": [{"name": name, "text": CRITERION_TEXT[name]} for name in CRITERIA],
            "scale": {"min": SCORE_MIN, "max": SCORE_MAX, "low": SCALE_WORDS[0], "high": SCALE_WORDS[1]},
            "columns": list(SHEET_COLUMNS), "sheet_prefix": PAGE_SHEET_PREFIX,
            "clips": [{"id": clip, "video": entry["video"], "panels": list(entry["panels"])}
                      for clip, entry in key_clips.items()]}


def write_page(folder: str | os.PathLike, key_clips: dict) -> None:
    """The rating page `folder/index.html`: one self-contained file, the clips embedded as JSON.

    Its progress is stored in the browser under an id made from the clips and their video bytes, so two
    studies never share answers and a re-made identical study keeps them.
    """
    folder = Path(folder)
    digest = hashlib.sha256()
    for clip, entry in key_clips.items():
        digest.update(json.dumps([clip, list(entry["panels"])]).encode())
        digest.update((folder / entry["video"]).read_bytes())
    data = json.dumps(page_data(key_clips, digest.hexdigest()[:16]), ensure_ascii=False)
    # inside <script>, "</script" or "<!--" would end or confuse the element: escape <, > and &
    data = data.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    template = importlib.resources.files("realm_sim.apps").joinpath("study_page", PAGE_FILE).read_text(encoding="utf-8")
    with atomic_path(folder / PAGE_FILE) as tmp:
        tmp.write_text(template.replace("__STUDY_DATA__", data), encoding="utf-8")


def write_key(path: str | os.PathLike, key: dict) -> None:
    write_json(key, path)


def load_key(path: str | os.PathLike) -> dict:
    """Read and check an answer key written by `study make`."""
    path = Path(path)
    try:
        key = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: answer key not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{path}: not a readable answer key ({err})") from None
    if not isinstance(key, dict) or key.get("format") != KEY_FORMAT or not isinstance(key.get("clips"), dict):
        raise InputError(f"{path}: not an answer key of `realm-sim study make` (format '{KEY_FORMAT}')")
    for clip, entry in key["clips"].items():
        panels = entry.get("panels") if isinstance(entry, dict) else None
        if not isinstance(panels, dict) or not panels:
            raise InputError(f"{path}: clip '{clip}' has no panels")
        check = entry.get("attention")
        if check is not None and (isinstance(check, bool) or check not in range(SCORE_MIN, SCORE_MAX + 1)):
            raise InputError(f"{path}: clip '{clip}': 'attention' must be the score {SCORE_MIN}-{SCORE_MAX} "
                             f"its video asks for, got {check!r}")
    return key


@dataclass(frozen=True)
class MadeStudy:
    out: Path  # the rater folder
    key_path: Path
    clips: dict[str, dict]  # study clip id -> {"source", "video", "panels"}


def default_key_path(out: Path) -> Path:
    """The answer key beside the rater folder, not inside it: `<out>.key.json`."""
    return out.with_name(out.name + ".key.json")


def _check_request(data, methods: dict, out: Path, key_path: Path, *, clips: int, truth: bool, overwrite: bool,
                   attention_checks: int) -> None:
    """make_study's checks of its arguments and outputs, before anything is read or rendered."""
    from realm_sim.util import check_writable

    if key_path.resolve().is_relative_to(out.resolve()):
        raise InputError(f"{key_path}: the answer key must be kept apart, outside the rater folder {out}")
    if not methods and not truth:
        raise InputError("--methods: no methods to compare")
    if len(methods) + int(truth) < 2:
        raise InputError("--methods: a side-by-side study needs at least two methods (add another or --truth)")
    if clips < 1:
        raise InputError(f"--clips: must be at least 1, got {clips}")
    if attention_checks < 0:
        raise InputError(f"--attention-checks: must be 0 or more, got {attention_checks}")
    check_writable(out, overwrite, "rater folder")
    check_writable(key_path, overwrite, "answer key")
    if key_path.is_dir():
        raise InputError(f"{key_path}: the answer key is a file; this is a folder")
    refuse_overwriting_inputs(key_path, itertools.chain(Path(data).rglob("*"),
                                                     *(Path(folder).rglob("*") for folder in methods.values())))


def _load_motions(dataset, split: str, methods: dict, by_id: dict, truth: bool) -> dict[str, dict]:
    """Clip id -> method name -> its motion (TRUTH: the data set's listener), each at the data set's rate."""
    from realm_sim.motion import load_motion_npz

    motions = {}
    for clip_id, clip in by_id.items():
        motions[clip_id] = {name: load_motion_npz(Path(folder) / split / f"{clip_id}.npz")
                            for name, folder in methods.items()}
        if truth:
            motions[clip_id][TRUTH] = clip.listener_motion
        for name, motion in motions[clip_id].items():
            if abs(motion.fps - dataset.fps) > 1e-6:
                raise InputError(f"method '{name}', clip '{clip_id}': {motion.fps} fps, "
                                 f"the data set is {dataset.fps} fps")
    return motions


def _plan_clips(chosen: list[str], names: list[str], attention_checks: int, rng) -> dict[str, dict]:
    """Study clip id -> {"source", "video", "panels"} (+ "attention": the asked score) in the study's order:
    the chosen clips, with `attention_checks` repeats of random chosen clips at random places."""
    total = len(chosen) + attention_checks
    study_ids = [f"clip{i + 1:0{max(2, len(str(total)))}d}" for i in range(total)]
    panels = assign_panels(names, study_ids, rng)
    checks = set(rng.choice(total, size=attention_checks, replace=False).tolist())
    sources = iter(chosen)
    key_clips = {}
    for i, sid in enumerate(study_ids):
        entry = {"source": chosen[int(rng.integers(len(chosen)))] if i in checks else next(sources),
                 "video": f"{VIDEOS_DIR}/{sid}.mp4", "panels": panels[sid]}
        if i in checks:
            entry["attention"] = int(rng.choice([1, 2, 4, 5]))  # not 3, the easy middle answer
        key_clips[sid] = entry
    return key_clips


def make_study(data: str | os.PathLike, split: str, methods: dict[str, str | os.PathLike], *, clips: int,
               out: str | os.PathLike, key_path: str | os.PathLike | None = None, seed: int = 0,
               truth: bool = False, size: tuple[int, int] = (320, 320), camera: str | None = None,
               spec_path=None, rules_path=None, overwrite: bool = False, progress: bool = False,
               attention_checks: int = 0) -> MadeStudy:
    """Render `clips` random clips of `split`, the methods side by side in a random order per clip.

    `methods` maps a name to a policy's batch output folder (`<folder>/<split>/<clip>.npz`); with
    `truth` the data set's listener motion is one more method, named TRUTH. Clips are drawn from
    those every method has. `attention_checks` more clips (a random chosen clip each, at random places
    in the clip order) carry a caption asking for one score. Everything is checked (folders, motions,
    frame rates) before rendering.
    """
    from realm_sim.apps.demo import render_panels
    from realm_sim.data.datasets import open_dataset
    from realm_sim.grounding.retarget import load_rules
    from realm_sim.spec import load_spec

    out = Path(out)
    key_path = Path(key_path) if key_path is not None else default_key_path(out)
    _check_request(data, methods, out, key_path, clips=clips, truth=truth, overwrite=overwrite,
                   attention_checks=attention_checks)
    spec = load_spec(spec_path) if spec_path is not None else load_spec()
    rules = load_rules(rules_path, channels=spec.names) if rules_path is not None else None
    dataset = open_dataset(data)
    if dataset.preset != "robot":
        raise InputError(f"{data}: data set preset is {dataset.preset}; only the robot preset drives the twin")
    ids = dataset.clip_ids(split)
    available = set(ids)
    for name, folder in methods.items():
        folder = Path(folder) / split
        if not folder.is_dir():
            raise InputError(f"{folder}: not found (method '{name}' needs its batch output <DIR>/{split}/<clip>.npz)")
        available &= {p.stem for p in folder.glob("*.npz")}
    common = [c for c in ids if c in available]
    if len(common) < clips:
        raise InputError(f"--clips {clips}: only {len(common)} clip(s) of split '{split}' have motion "
                         "from every method")
    rng = np.random.default_rng(seed)
    chosen = [common[i] for i in sorted(rng.choice(len(common), size=clips, replace=False))]
    by_id = {clip_id: dataset.clip(split, clip_id) for clip_id in chosen}  # only the clips the study shows
    names = list(methods) + ([TRUTH] if truth else [])
    motions = _load_motions(dataset, split, methods, by_id, truth)
    key_clips = _plan_clips(chosen, names, attention_checks, rng)
    with output_folder(out, overwrite=overwrite, inputs=(data, *methods.values(), spec_path, rules_path)) as tmp:
        (tmp / VIDEOS_DIR).mkdir()
        for sid, entry in key_clips.items():
            clip = by_id[entry["source"]]
            render_panels([motions[entry["source"]][m] for m in entry["panels"].values()], list(entry["panels"]),
                          tmp / entry["video"], audio=clip.audio_path, spec=spec, rules=rules,
                          camera=camera or "front", size=size, progress=progress, desc=sid,
                          notice=attention_notice(entry["attention"]) if "attention" in entry else None)
        write_sheet(tmp / SHEET_FILE, key_clips)
        write_instructions(tmp / INSTRUCTIONS_FILE, key_clips)
        write_page(tmp, key_clips)
        # the key last but inside: if it cannot be written, the rater folder is discarded with it
        write_key(key_path, {"format": KEY_FORMAT, "data": str(data), "split": split, "seed": seed,
                             "methods": {name: str(folder) for name, folder in methods.items()}
                             | ({TRUTH: f"{data} (listener.npz)"} if truth else {}),
                             "clips": key_clips})
    return MadeStudy(out=out, key_path=key_path, clips=key_clips)


@dataclass(frozen=True)
class Rating:
    rater: str
    clip: str
    panel: str
    method: str
    scores: dict[str, int]  # criterion -> 1..5
    attention: int | None = None  # on an attention-check clip: the score its video asks for


def sheet_files(paths: list[str | os.PathLike]) -> list[Path]:
    """The sheets named: each path a file, or a folder standing for its `*.csv` files (not its subfolders)."""
    files = []
    for path in map(Path, paths):
        if path.is_dir():
            found = sorted(p for p in path.glob("*.csv") if p.is_file())
            if not found:
                raise InputError(f"{path}: no ratings sheets (*.csv) in this folder")
            files += found
        else:
            files.append(path)
    return files


def read_ratings(paths: list[str | os.PathLike], key: dict) -> list[Rating]:
    """Read one or more filled-in sheets (files, or folders of them) and unblind them with `key`.

    Every problem is an InputError naming the file, row (the CSV line number, header = 1) and column:
    a missing column, an empty rater, an unknown clip or panel, a score that is not a whole number in
    1-5, the same rater rating the same panel twice.
    """
    ratings, seen = [], {}
    paths = sheet_files(paths)
    for path in paths:
        try:
            with open(path, newline="", encoding="utf-8-sig") as f:
                lines = f.read().splitlines()
        except FileNotFoundError:
            raise InputError(f"{path}: ratings sheet not found") from None
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"{path}: cannot read ratings sheet ({err})") from None
        reader = csv.DictReader(lines)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in SHEET_COLUMNS if c not in header]
        if missing:
            raise InputError(f"{path}: row 1: missing column '{missing[0]}' (expected {', '.join(SHEET_COLUMNS)})")
        reader.fieldnames = header
        for row in reader:
            where = f"{path}: row {reader.line_num}"
            values = {c: (row.get(c) or "").strip() for c in SHEET_COLUMNS}
            if not any(values.values()):
                continue  # a blank line
            if not values["rater"]:
                raise InputError(f"{where}, column 'rater': empty (every row needs the rater's id)")
            clip = values["clip"]
            if clip not in key["clips"]:
                raise InputError(f"{where}, column 'clip': unknown clip '{clip}' (not in the answer key)")
            panels = key["clips"][clip]["panels"]
            if values["panel"] not in panels:
                raise InputError(f"{where}, column 'panel': clip '{clip}' has no panel '{values['panel']}' "
                                 f"(panels {', '.join(panels)})")
            scores = {}
            for criterion in CRITERIA:
                raw = values[criterion]
                try:
                    score = int(raw)
                except ValueError:
                    raise InputError(f"{where}, column '{criterion}': '{raw}' is not a whole number "
                                     f"{SCORE_MIN}-{SCORE_MAX}") from None
                if not SCORE_MIN <= score <= SCORE_MAX:
                    raise InputError(f"{where}, column '{criterion}': score {score} is outside "
                                     f"{SCORE_MIN}-{SCORE_MAX}")
                scores[criterion] = score
            ident = (values["rater"], clip, values["panel"])
            if ident in seen:
                raise InputError(f"{where}, column 'panel': rater '{ident[0]}' already rated clip '{clip}' "
                                 f"panel '{ident[2]}' ({seen[ident]})")
            seen[ident] = where
            ratings.append(Rating(values["rater"], clip, values["panel"], panels[values["panel"]], scores,
                                  key["clips"][clip].get("attention")))
    if not ratings:
        raise InputError(f"{', '.join(map(str, paths))}: no ratings (every row is blank)")
    return ratings


@dataclass(frozen=True)
class Comparison:
    """Wilcoxon signed-rank test of `best` against `other` on one criterion, paired by (rater, clip)."""

    criterion: str
    best: str
    other: str
    pairs: int
    mean_difference: float  # best minus other
    statistic: float
    p_value: float


@dataclass(frozen=True)
class StudyResult:
    methods: tuple[str, ...]
    raters: int
    ratings: int
    mos: dict[str, dict[str, float]]  # method -> criterion -> mean opinion score
    std: dict[str, dict[str, float]]
    count: dict[str, int]  # method -> rated panels
    comparisons: tuple[Comparison, ...]
    excluded_raters: tuple[str, ...] = ()  # failed or skipped an attention check

    def as_dict(self) -> dict:
        return {"methods": list(self.methods), "raters": self.raters, "ratings": self.ratings,
                "excluded_raters": list(self.excluded_raters),
                "mos": self.mos, "std": self.std, "count": self.count,
                "comparisons": [c.__dict__ for c in self.comparisons]}


def analyze(ratings: list[Rating], attention_clips: tuple[str, ...] = ()) -> StudyResult:
    """Mean opinion scores per method and criterion; the best method per criterion tested against each other.

    Raters who gave any score other than the one asked for on an attention-check clip, or who left one of
    the `attention_clips` (the key's checks) unrated, are left out; attention-check ratings never count.
    """
    rated = {(r.rater, r.clip) for r in ratings}
    excluded = tuple(sorted({r.rater for r in ratings if r.attention is not None
                             and any(v != r.attention for v in r.scores.values())}
                            | {r.rater for r in ratings if any((r.rater, c) not in rated for c in attention_clips)}))
    ratings = [r for r in ratings if r.attention is None and r.rater not in excluded]
    if not ratings:
        raise InputError(f"no ratings left to analyse ({len(excluded)} rater(s) failed or skipped an attention check: "
                         f"{', '.join(excluded)})")
    methods = tuple(sorted({r.method for r in ratings}))
    by_method = {m: [r for r in ratings if r.method == m] for m in methods}
    mos = {m: {c: float(np.mean([r.scores[c] for r in rs])) for c in CRITERIA} for m, rs in by_method.items()}
    std = {m: {c: float(np.std([r.scores[c] for r in rs], ddof=1)) if len(rs) > 1 else 0.0 for c in CRITERIA}
           for m, rs in by_method.items()}
    # (rater, clip) -> method -> scores: a rater sees every method of a clip, so these pair up.
    cells: dict[tuple[str, str], dict[str, dict[str, int]]] = {}
    for r in ratings:
        cells.setdefault((r.rater, r.clip), {})[r.method] = r.scores
    comparisons = []
    for criterion in CRITERIA:
        best = max(methods, key=lambda m: (mos[m][criterion], m))
        for other in methods:
            if other == best:
                continue
            diff = np.array([cell[best][criterion] - cell[other][criterion]
                             for cell in cells.values() if best in cell and other in cell], dtype=float)
            if len(diff) == 0 or not np.any(diff):
                statistic, p_value = 0.0, 1.0  # nothing to test: no pairs, or every pair tied
            else:
                test = stats.wilcoxon(diff, zero_method="wilcox", alternative="two-sided")
                statistic, p_value = float(test.statistic), float(test.pvalue)
            comparisons.append(Comparison(criterion, best, other, int(len(diff)),
                                          float(diff.mean()) if len(diff) else 0.0, statistic, p_value))
    return StudyResult(methods=methods, raters=len({r.rater for r in ratings}), ratings=len(ratings),
                       mos=mos, std=std, count={m: len(rs) for m, rs in by_method.items()},
                       comparisons=tuple(comparisons), excluded_raters=excluded)


def format_report(result: StudyResult) -> str:
    """Plain-text tables: MOS (± std) per method and criterion, then the Wilcoxon tests."""
    width = max(12, *(len(m) for m in result.methods)) + 2
    lines = [f"{result.ratings} rated panels from {result.raters} rater(s); scores {SCORE_MIN}-{SCORE_MAX}, "
             "higher is better; * marks the best mean per criterion"]
    if result.excluded_raters:
        lines.append(f"left out, failed or skipped an attention check: {', '.join(result.excluded_raters)}")
    lines += ["",
             "method".ljust(width) + "".join(c[:15].rjust(17) for c in CRITERIA) + "n".rjust(6)]
    best = {c: max(result.methods, key=lambda m: (result.mos[m][c], m)) for c in CRITERIA}
    for m in result.methods:
        cells = "".join(f"{result.mos[m][c]:.2f} ± {result.std[m][c]:.2f}{'*' if best[c] == m else ' '}".rjust(17)
                        for c in CRITERIA)
        lines.append(m.ljust(width) + cells + str(result.count[m]).rjust(6))
    lines += ["", "Wilcoxon signed-rank test (two-sided), best method vs each other, paired by (rater, clip):",
              "criterion".ljust(17) + "best".ljust(width) + "other".ljust(width)
              + "pairs".rjust(6) + "mean diff".rjust(11) + "W".rjust(9) + "p".rjust(11)]
    for c in result.comparisons:
        lines.append(c.criterion.ljust(17) + c.best.ljust(width) + c.other.ljust(width) + str(c.pairs).rjust(6)
                     + f"{c.mean_difference:+.2f}".rjust(11) + f"{c.statistic:.1f}".rjust(9)
                     + f"{c.p_value:.2e}".rjust(11))
    return "\n".join(lines)
