"""realm-sim tune: grid validation, Pareto choice, crash isolation, and a small real sweep end to end."""

import csv
import json
import os

import numpy as np
import pytest
import yaml

from realm_sim import cli, constants
from realm_sim.apps import tuning
from realm_sim.errors import InputError
from realm_sim.motion import neutral_motion, save_motion_npz
from realm_sim.spec import load_spec


@pytest.fixture(scope="module")
def spec():
    return load_spec()


def _grid(tmp_path, raw, name="grid.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return path


def _listener_motion(seconds=3.0, fps=30.0, seed=0):
    """A short listener clip: 1 s rest, two 290 ms blinks, a 1.5 Hz nod and slow expression drift."""
    frames = int(seconds * fps)
    t = np.arange(frames) / fps
    rng = np.random.default_rng(seed)
    motion = neutral_motion(frames, fps)
    drift = np.cumsum(rng.normal(0, 0.02, (frames, 52)), axis=0)
    motion.expression[:] = np.clip(0.2 + drift - drift[:1], 0, 1)
    for name in ("eyeBlinkLeft", "eyeBlinkRight"):
        column = np.zeros(frames)
        for start_s in (1.3, 2.3):
            phase = (t - start_s) / tuning.BLINK_DURATION_S - 0.5
            column += np.where(np.abs(phase) < 0.5, 0.5 * (1 + np.cos(2 * np.pi * phase)), 0.0)
        motion.expression[:, constants.ARKIT_BLENDSHAPES.index(name)] = column
    motion.pose[:, 0] = np.where(t > 1.0, 0.1 * np.sin(2 * np.pi * 1.5 * (t - 1.0)), 0.0)
    return motion


# --- the grid ------------------------------------------------------------------------------------

def test_default_grid_covers_every_group(spec):
    grid = tuning.parse_grid(tuning.DEFAULT_GRID, spec)
    assert [g.group for g in grid.groups] == list(tuning.CHANNEL_GROUPS)
    assert sorted(c for g in grid.groups for c in g.channels) == sorted(constants.CHANNELS)
    settings = tuning.settings_for(grid)
    assert settings[0].group is None  # the current spec first, once
    assert all(s.params != {"limits_scale": 1.0, "kp_scale": 1.0} for s in settings[1:])
    assert len(settings) == 1 + grid.size - len(grid.groups)


def test_channel_selection_and_absolute_values(spec):
    raw = {"groups": {"head": {"v_max": {"values": [1.0, 2.0]}, "kp": {"scale": [2.0]}}},
           "default": {"limits": {"scale": [0.5]}}}
    grid = tuning.parse_grid(raw, spec, ["head", "eyelid_upper_left", "eyelid_upper_right"])
    assert {g.group: g.channels for g in grid.groups} == {
        "head": ("head_pitch", "head_yaw", "head_roll"), "eyelids": ("eyelid_upper_left", "eyelid_upper_right")}
    head = grid.groups[0].points()
    assert head == [{"v_max": 1.0, "kp_scale": 2.0}, {"v_max": 2.0, "kp_scale": 2.0}]
    gains = {c: {"kp": 10.0, "kv": 1.0} for c in spec.names}
    tuned = tuning.apply_setting(spec, grid.groups[0].channels, head[0], gains)
    assert tuned["head_yaw"].v_max == 1.0 and tuned["head_yaw"].kp == 20.0
    assert tuned["head_yaw"].a_max == spec["head_yaw"].a_max and tuned["head_yaw"].kv is None
    assert tuned["gaze_yaw"] == spec["gaze_yaw"]
    lids = tuning.apply_setting(spec, grid.groups[1].channels, {"limits_scale": 0.5}, gains)
    for field in tuning.RATE_FIELDS:
        assert getattr(lids["eyelid_upper_left"], field) == 0.5 * getattr(spec["eyelid_upper_left"], field)
    assert lids["eyelid_lower_left"] == spec["eyelid_lower_left"]


@pytest.mark.parametrize("raw, message", [
    ({"default": {"limits": {"scale": []}}}, "empty range"),
    ({"default": {"limits": {"scale": [1.0, 0.0]}}}, "0.0 is not a finite positive number"),
    ({"groups": {"head": {"kp": {"values": [-5]}}}}, "-5 is not a finite positive number"),
    ({"groups": {"head": {"kv": {"scale": [".5"]}}}}, "'.5' is not a finite positive number"),
    ({"groups": {"neck": {"kp": {"scale": [2]}}}}, "groups.neck: unknown channel group"),
    ({"groups": {"head": {"stiffness": {"scale": [2]}}}}, "unknown parameter 'stiffness'"),
    ({"groups": {"head": {"limits": {"values": [2]}}}}, "only 'scale'"),
    ({"groups": {"head": {"kp": [1, 2]}}}, "expected {scale: [...]} or {values: [...]}"),
    ({"channel_groups": {"lids": ["eyelid_upper_left", "eyelid_middle"]}}, "unknown channel 'eyelid_middle'"),
    ({}, "sweeps nothing"),
    ({"groups": {"head": {"kp": {"scale": [1]}}}}, "every point is the current spec"),
])
def test_bad_grids_are_refused(spec, raw, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]").replace("{", r"\{")
                       .replace("}", r"\}").replace(".", r"\.")):
        tuning.parse_grid(raw, spec, source="grid.yaml")


def test_bad_input_exits_2_before_any_sweep(tmp_path, capsys):
    motion = tmp_path / "clip.npz"
    save_motion_npz(motion, _listener_motion(1.5))
    bad_grid = _grid(tmp_path, {"groups": {"head": {"v_max": {"scale": [2, -1]}}}})
    cases = [
        (["--motion", str(tmp_path / "missing.npz")], "missing.npz: file not found"),
        (["--motion", str(motion), "--grid", str(bad_grid)], "-1 is not a finite positive number"),
        (["--motion", str(motion), "--channels", "head,elbow"], "unknown channel or group 'elbow'"),
        (["--motion", str(motion), "--workers", "0"], "--workers: must be at least 1"),
    ]
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a zip file")
    cases.append((["--motion", str(motion), str(broken)], "broken.npz: not a readable .npz"))
    for args, message in cases:
        out = tmp_path / "out"
        assert cli.main(["tune", *args, "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
        assert not out.exists()


# --- the Pareto front and the choice -------------------------------------------------------------

def test_pareto_front_and_knee_on_synthetic_numbers():
    points = np.array([[1.0, 9.0], [2.0, 4.0], [3.0, 3.5], [4.0, 1.0], [3.0, 5.0], [2.0, 4.0]])
    assert tuning.pareto_mask(points).tolist() == [True, True, True, True, False, True]
    # Scaled to the front's range, (2, 4) -> (1/3, 3/8) is nearest the ideal corner.
    assert tuning.knee_index(points[:4]) == 1
    assert tuning.knee_index(np.array([[1.0, 1.0]])) == 0


def _row(setting, rmse, jerk, **extra):
    row = {"setting": setting, "label": f"g: limits ×{setting}", "current": setting == 0, "status": "ok",
           "tracking_rmse": rmse, "jerk": jerk, "lag_ms": 20.0, "peak_force_ratio": 0.5, "overshoots": 0,
           "violations": 0, "blink_retention": 1.0, "blink_travel": 0.95, "nod_amplitude": 0.97, "nod_lag_ms": 30.0}
    row.update(extra)
    return row


def test_choice_skips_settings_that_fail_a_check():
    rows = [_row(0, 0.03, 58.0), _row(1, 0.01, 60.0, blink_travel=0.6), _row(2, 0.02, 55.0),
            _row(3, 0.05, 10.0, peak_force_ratio=1.4), _row(4, 0.06, 20.0), _row(5, 0.04, 80.0, status="crashed"),
            _row(6, 0.03, 30.0)]
    choice = tuning.choose(rows, ("eyelid_upper_left",))
    assert [r["feasible"] for r in rows] == [True, False, True, False, True, False, True]
    assert rows[1]["infeasible_because"] == "blink travel 60% < 85%"
    assert rows[3]["infeasible_because"] == "peak force 1.40 of forcerange"
    assert [r["setting"] for r in choice["front"]] == [2, 4, 6]
    assert choice["row"]["setting"] == 6 and rows[6]["recommended"] and not rows[0]["recommended"]
    assert choice["why"].startswith("limits ×6: knee of the rmse-jerk front (3 of 4 feasible settings on it)")
    # The blink probe does not bind a group without an upper lid: setting 1 joins that group's front.
    jaw = tuning.choose(rows, ("jaw_pitch",))
    assert [r["setting"] for r in jaw["front"]] == [1, 2, 4, 6]
    # No feasible setting: the current values are kept, and the reason says so.
    for row in rows:
        row["nod_lag_ms"] = 80.0
    kept = tuning.choose(rows, ("head_pitch",))
    assert kept["row"]["current"] and kept["why"].startswith("no feasible setting in the grid")
    # A group the motions do not move keeps its values whatever the numbers say.
    rows[0]["lag_ms"] = None
    still = tuning.choose(rows, ("jaw_pitch",))
    assert still["row"]["current"] and "do not move" in still["why"]


# --- crashes ------------------------------------------------------------------------------------

def _evaluate_or_crash(setting, context):
    """Stand-in evaluation: setting 2 kills its process, setting 3 raises, the rest succeed at once."""
    if setting.id == 2:
        os._exit(7)
    if setting.id == 3:
        raise ValueError("bad gains")
    return {"value": setting.id}


def test_crashing_setting_is_reported_and_the_sweep_goes_on(spec):
    settings = [tuning.Setting(i, "head" if i else None, {"kp_scale": float(i)} if i else {}) for i in range(6)]
    context = tuning.SweepContext(spec=spec, motions=[], motion_names=[], groups={"head": ()}, gains={})
    records = tuning.run_sweep(settings, context, workers=2, evaluate=_evaluate_or_crash, progress=False)
    assert records[2]["status"] == "crashed" and "died" in records[2]["error"]
    assert records[3] == {"status": "error", "error": "ValueError: bad gains", "seconds": records[3]["seconds"]}
    assert all(records[i]["status"] == "ok" and records[i]["value"] == i for i in (0, 1, 4, 5))


# --- a small real sweep ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    motion = folder / "listener.npz"
    save_motion_npz(motion, _listener_motion())
    grid = _grid(folder, {"groups": {"eyelids": {"v_max": {"scale": [0.35, 0.6, 1.5]}},
                                     "head": {"v_max": {"scale": [0.2, 0.7, 1.5]}}}})
    out = folder / "out"
    assert cli.main(["tune", "--motion", str(motion), "--grid", str(grid), "--workers", "2",
                     "--out", str(out), "--no-progress"]) == 0
    return out


def test_looser_velocity_limits_never_rate_limit_more(small_sweep):
    """Eyelids and head sweep v_max alone (the issue's "looser velocity limits"): looser never rate-limits more.

    Loosening a_max and j_max too is left out of this check: it changes the shape of Ruckig's jerk-limited
    path between two frames, so a few more ticks can cross the 1%-of-span line without any binding."""
    with open(small_sweep / tuning.RESULTS_CSV) as f:
        rows = list(csv.DictReader(f))
    for group, column in (("eyelids", "v_max_scale"), ("head", "v_max_scale")):
        done = sorted((float(r[column]), float(r["rate_limited_fraction"]))
                      for r in rows if r["group"] == group and r["status"] == "ok")
        assert len(done) >= 3, f"{group}: too few settings ran: {rows}"
        fractions = [f for _, f in done]
        assert all(b <= a + 1e-9 for a, b in zip(fractions, fractions[1:])), (group, done)
    assert fractions[0] > fractions[-1]  # the limiter does bind on the tightest setting


def test_recommended_spec_loads_and_keeps_blinks_and_nods(small_sweep):
    names = sorted(p.name for p in small_sweep.iterdir())
    assert names == sorted(["grid.yaml", "pareto.png", "pareto_eyelids.png", "pareto_head.png",
                            "recommendation.json", "recommended_spec.yaml", "results.csv", "results.json"])
    recommended = load_spec(small_sweep / tuning.RECOMMENDED_SPEC)
    assert recommended.names == constants.CHANNELS
    header = (small_sweep / tuning.RECOMMENDED_SPEC).read_text().split("timing:")[0]
    assert "eyelids:" in header and "head:" in header
    fidelity = tuning.probe_fidelity(recommended)
    assert fidelity["blink_travel"] >= 0.85
    assert fidelity["nod_amplitude"] >= 0.90 and fidelity["nod_lag_ms"] < 50.0
    report = json.loads((small_sweep / tuning.RECOMMENDATION_JSON).read_text())
    assert report["validation"]["passed"] and report["validation"]["violations"] == 0
    for group, choice in report["groups"].items():
        for name, values in choice["channels"].items():
            assert values["v_max"] == recommended[name].v_max
    assert (small_sweep / "pareto_head.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = small_sweep.parent / "play"
    assert cli.main(["play", str(small_sweep.parent / "listener.npz"), "--spec",
                     str(small_sweep / tuning.RECOMMENDED_SPEC), "--out", str(run)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0
