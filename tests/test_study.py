"""The blinded study kit: analysis recovers a better method, bad sheets fail on one line, made videos match the key,
the rating page works in a real browser (Debian's headless chromium) and loads nothing outside its folder."""

from __future__ import annotations

import csv
import json
import os
import re
import time
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from realm_sim.apps import study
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


def _page_data(html):
    """The JSON the rating page embeds."""
    return json.loads(re.search(r'<script id="study-data" type="application/json">(.*?)</script>', html, re.S)[1])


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

from video_probe import read_video, video_streams  # noqa: E402

from realm_sim import constants  # noqa: E402
from realm_sim.apps.demo import render_panels  # noqa: E402
from realm_sim.audio import save_wav  # noqa: E402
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
    assert [c["id"] for c in _page_data((out / study.PAGE_FILE).read_text())["clips"]] == list(key["clips"])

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


# --- the rating page ----------------------------------------------------------------------------

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
# A PNG path: the browser test also saves the page, with full-size panels, as docs/demo.md shows it.
SCREENSHOT = os.environ.get("REALM_SIM_STUDY_SCREENSHOT")


class _Tags(HTMLParser):
    """Every start tag of a page, with its attributes."""

    def __init__(self):
        super().__init__()
        self.tags = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_page_names_nothing_outside_its_folder(tmp_path):
    """No URL, no loading element, no request API; only the videos beside it, and nothing of the key."""
    key = _key(["a", "b", "c"], clips=3)
    key["clips"]["clip02"]["attention"] = 4
    (tmp_path / study.VIDEOS_DIR).mkdir()
    for clip, entry in key["clips"].items():
        entry["video"] = f"{study.VIDEOS_DIR}/{clip}.mp4"
        (tmp_path / entry["video"]).write_bytes(clip.encode())
    study.write_page(tmp_path, key["clips"])
    html = (tmp_path / study.PAGE_FILE).read_text()
    assert not re.search(r"(?i)\b[a-z][a-z0-9+.-]*://", html) and "data:" not in html  # no http://, file://, ...
    assert not re.search(r"(?i)(?<![\w.])url\(|@import|\bfetch\(|XMLHttpRequest|WebSocket|EventSource|sendBeacon|"
                         r"\bimport\(|\.open\(", html)  # no CSS url(), no request from the script
    parser = _Tags()
    parser.feed(html)
    urls = {"src", "href", "action", "formaction", "poster", "srcset", "data", "background", "manifest"}
    assert not [(t, a) for t, attrs in parser.tags for a in attrs if a in urls]  # the page loads nothing itself
    assert not {t for t, _ in parser.tags} & {"link", "img", "iframe", "object", "embed", "source", "base", "audio"}
    data = _page_data(html)
    for entry in data["clips"]:  # what it loads at run time: the videos beside it
        assert set(entry) == {"id", "video", "panels"}  # no method, source clip or attention score
        assert (tmp_path / entry["video"]).resolve().is_relative_to(tmp_path.resolve())
        assert (tmp_path / entry["video"]).is_file() and not entry["video"].startswith(("/", "."))
    assert data["columns"] == list(study.SHEET_COLUMNS)
    assert "attention" not in json.dumps(data["clips"])


def test_analyze_reads_a_folder_of_sheets(tmp_path):
    key = _key(["a", "b"], clips=2)
    rows = _synthetic_ratings(key, {"a": 4.0, "b": 2.0}, raters=3)
    returned = tmp_path / "returned"
    returned.mkdir()
    for rater in ("rater00", "rater01", "rater02"):
        _write_sheet(returned / f"ratings_{rater}.csv", [r for r in rows if r[0] == rater])
    (returned / "notes.txt").write_text("not a sheet")
    assert len(study.read_ratings([returned], key)) == len(rows)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty: no ratings sheets"):
        study.read_ratings([tmp_path / "empty"], key)


@pytest.fixture
def browser(tmp_path):
    """Debian's chromium, headless under selenium (no driver or browser download), a 1280x720 viewport.

    Yields (driver, the folder its downloads go to).
    """
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        pytest.fail(f"{CHROMIUM} or {CHROMEDRIVER} missing: apt-get install -y chromium chromium-driver "
                    "(the README's test set-up)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'profile'}"):
        options.add_argument(flag)
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    options.add_experimental_option("prefs", {"download.default_directory": str(downloads),
                                              "download.prompt_for_download": False})
    options.set_capability("goog:loggingPrefs", {"performance": "ALL"})  # DevTools' network log
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)  # a path: no selenium-manager
    try:
        driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                               {"width": 1280, "height": 720, "deviceScaleFactor": 1, "mobile": False})
        yield driver, downloads
    finally:
        driver.quit()


def _wait(condition, what, timeout=10.0):
    end = time.monotonic() + timeout
    while not (value := condition()):
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)
    return value


class _Page:
    """The rating page in the browser: its score groups, clicks, checked scores and title."""

    def __init__(self, driver):
        from selenium.webdriver.common.by import By

        self.driver, self.by = driver, By

    def group(self, panel, criterion):
        return self.driver.find_element(self.by.CSS_SELECTOR,
                                        f"#ratings fieldset[data-panel='{panel}'][data-criterion='{criterion}']")

    def click(self, panel, criterion, value):
        self.group(panel, criterion).find_element(self.by.XPATH, f".//label[input[@value='{value}']]").click()

    def checked(self):
        return {(g.get_attribute("data-panel"), g.get_attribute("data-criterion")): int(i.get_attribute("value"))
                for g in self.driver.find_elements(self.by.CSS_SELECTOR, "#ratings fieldset.score")
                for i in g.find_elements(self.by.CSS_SELECTOR, "input:checked")}

    def title(self):
        return self.driver.find_element(self.by.ID, "clip-title").text


def _check_video(driver, entry, out, width, first: bool):
    """The browser plays the video study make wrote: decoded frames of the right size, no error; on the first
    clip also its audio, and the layout at 1280x720."""
    from selenium.webdriver.common.by import By

    video = driver.find_element(By.ID, "video")
    state = _wait(lambda: driver.execute_script(
        "const v = arguments[0]; return (v.readyState >= 2 || v.error) && "
        "[v.readyState, v.error && v.error.message, v.videoWidth, v.currentSrc]", video), "the video")
    assert state[1] is None and state[2] == 3 * width and state[3] == (out / entry["video"]).as_uri(), state
    if first:
        driver.execute_script("arguments[0].muted = true; arguments[0].play()", video)
        _wait(lambda: driver.execute_script("return arguments[0].webkitAudioDecodedByteCount > 0 "
                                            "&& arguments[0].currentTime > 0.2", video), "audio and frames")
        driver.execute_script("arguments[0].pause(); arguments[0].muted = false", video)
        page = driver.execute_script(  # at 1280x720 the video, every score and Next are in view
            "const r = e => document.getElementById(e).getBoundingClientRect();"
            "return [r('video').height, r('video').right, r('next').bottom, innerWidth, innerHeight]")
        assert page[0] >= 144 and page[1] <= page[3] and page[2] <= page[4], page
    return video


def _rate_half_then_reload(driver, page, cells, entry, i, n_clips, wanted, video):
    """Half of clip 2 by mouse, a reload (nothing lost, the id not asked again), the rest by keyboard."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    for p, c in cells[:6]:
        page.click(p, c, wanted(entry, p, i))
    before = page.checked()
    if SCREENSHOT:
        driver.execute_script("arguments[0].currentTime = arguments[0].duration", video)
        time.sleep(1.0)
        driver.save_screenshot(SCREENSHOT)
    driver.refresh()
    assert page.title() == f"Clip 2 of {n_clips}" and page.checked() == before and len(before) == 6
    assert not driver.find_element(By.ID, "intro").is_displayed()
    assert "Rater rater7" in driver.find_element(By.ID, "rater-shown").text
    assert driver.find_element(By.ID, "progress-text").text == f"1 of {n_clips} clips rated"
    for p, c in cells[6:]:  # the rest by keyboard: focus 1, Space picks it, each arrow moves one up
        driver.execute_script("arguments[0].focus()",
                              page.group(p, c).find_element(By.CSS_SELECTOR, "input[value='1']"))
        ActionChains(driver).send_keys(Keys.SPACE + Keys.ARROW_RIGHT * (wanted(entry, p, i) - 1)).perform()
    driver.execute_script("document.getElementById('next').focus()")
    ActionChains(driver).send_keys(Keys.ENTER).perform()


def _check_saved_sheet(driver, downloads, key, wanted, n_clips):
    """Save: the browser's download is the sheet, with every score the test gave."""
    from selenium.webdriver.common.by import By

    assert driver.find_element(By.ID, "done").is_displayed()
    assert (f"All {n_clips} clips rated: {3 * n_clips} panels, {12 * n_clips} scores"
            in driver.find_element(By.ID, "done-text").text)
    assert len(driver.find_elements(By.CSS_SELECTOR, "#summary-body tr")) == 3 * n_clips
    driver.find_element(By.ID, "save").click()
    sheet = downloads / "ratings_rater7.csv"
    _wait(lambda: sheet.is_file() and not list(downloads.glob("*.crdownload")), "the saved sheet")
    assert "Saved ratings_rater7.csv" in driver.find_element(By.ID, "saved").text
    with open(sheet, newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == study.SHEET_COLUMNS and len(rows) == 1 + 3 * n_clips
    for rater, clip, panel, *scores in rows[1:]:
        i = list(key["clips"]).index(clip)
        assert rater == "rater7" and scores == [str(wanted(key["clips"][clip], panel, i))] * 4


def _check_requests(driver, out, key):
    """Every request the page made (DevTools' log): its folder, its download, the browser's media-control icons."""
    requests = [m["params"] for m in (json.loads(e["message"])["message"] for e in driver.get_log("performance"))
                if m["method"] == "Network.requestWillBeSent"
                and m["params"].get("documentURL", "").startswith(out.as_uri())]
    urls = {r["request"]["url"] for r in requests}
    assert {(out / e["video"]).as_uri() for e in key["clips"].values()} <= urls
    assert not [u for u in urls if not u.startswith((out.as_uri() + "/", "blob:", "data:image/svg+xml"))], urls


def test_rating_page_in_a_browser(tmp_path, study_inputs, browser, capsys):
    """A rater's whole session: id, every score through the page's controls, a reload, a refusal, the sheet."""
    from selenium.webdriver.common.by import By

    driver, downloads = browser
    root, methods = study_inputs
    out, key_path = tmp_path / "study", tmp_path / "study.key.json"
    width = 320 if SCREENSHOT else PANEL[0]
    assert main(["study", "make", "--data", str(root), "--split", "test", "--clips", "2", "--out", str(out),
                 "--size", f"{width}x{width}", "--seed", "3", "--attention-checks", "1",
                 "--methods"] + [f"{k}={v}" for k, v in methods.items()]) == 0
    key = study.load_key(key_path)
    clips = list(key["clips"].items())
    best = {"jaw": 5, "blink": 3, "yaw": 2}  # the scores the test gives each method (it knows them by the key)

    def wanted(entry, panel, i):  # one less on every other clip; an attention check gets what it asks for
        return entry.get("attention") or best[entry["panels"][panel]] - i % 2

    page = _Page(driver)
    cells = [(p, c) for p in "ABC" for c in study.CRITERIA]
    driver.get((out / study.PAGE_FILE).as_uri())
    assert "naturalness" in driver.find_element(By.ID, "criteria").text.lower()
    for c in study.CRITERIA:  # the criteria in the kit's own words
        assert study.CRITERION_TEXT[c] in driver.find_element(By.ID, "intro").text
    driver.find_element(By.ID, "start").click()  # no id yet: refused
    assert "rater id" in driver.find_element(By.ID, "rater-error").text
    driver.find_element(By.ID, "rater").send_keys("rater7")
    driver.find_element(By.ID, "start").click()

    for i, (clip, entry) in enumerate(clips):
        assert page.title() == f"Clip {i + 1} of {len(clips)}"
        assert [h.text for h in driver.find_elements(By.CSS_SELECTOR, "#ratings-head th")][1:] == [
            f"Panel {p}" for p in entry["panels"]]
        video = _check_video(driver, entry, out, width, first=i == 0)
        if i == 1:
            _rate_half_then_reload(driver, page, cells, entry, i, len(clips), wanted, video)
            continue
        last = i == len(clips) - 1
        for p, c in cells[:-1] if last else cells:
            page.click(p, c, wanted(entry, p, i))
        if last:  # one score missing: Finish is refused, naming it
            driver.find_element(By.ID, "next").click()
            error = driver.find_element(By.ID, "clip-error").text
            assert page.title() == f"Clip {i + 1} of {len(clips)}" and "Missing: panel C (preference)" in error
            assert page.group("C", "preference").get_attribute("aria-invalid") == "true"
            page.click("C", "preference", wanted(entry, "C", i))
        driver.find_element(By.ID, "next").click()

    _check_saved_sheet(driver, downloads, key, wanted, len(clips))
    _check_requests(driver, out, key)

    capsys.readouterr()
    assert main(["study", "analyze", str(downloads), "--key", str(key_path)]) == 0  # the folder of returned sheets
    report = capsys.readouterr().out
    assert next(line for line in report.splitlines() if line.startswith("jaw")).count("*") == len(study.CRITERIA)
    result = study.analyze(study.read_ratings([downloads], key), study.attention_clips(key))
    assert result.excluded_raters == () and result.ratings == 3 * 2  # the attention check passed, left out
    assert {c.best for c in result.comparisons} == {"jaw"}
