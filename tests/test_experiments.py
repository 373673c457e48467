"""The experiments' --quick modes: each writes its markdown table and JSON, with finite values and the right rows.

They share one cache folder, so the models trained by one script are reused by the next (as in full mode).
Who wins is not asserted: at this scale the numbers mean nothing.
"""

import importlib
import json
import math
import runpy
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("experiments")


def run_quick(name: str, work: Path, *options: str) -> tuple[str, dict]:
    argv, path = sys.argv, list(sys.path)
    sys.argv = [str(EXPERIMENTS / f"{name}.py"), "--quick", "--work", str(work), *options]
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        runpy.run_path(str(EXPERIMENTS / f"{name}.py"), run_name="__main__")
    finally:
        sys.argv, sys.path[:] = argv, path
    results = work / "quick_results"
    md = (results / f"{name}.md").read_text()
    assert md.startswith("# ") and "Command: `python " in md and "--quick" in md and "Wall time:" in md
    return md, json.loads((results / f"{name}.json").read_text())


def experiment(name: str):
    """The module experiments/<name>.py, imported with experiments/ on the path as the scripts run."""
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(EXPERIMENTS))


def finite(x) -> bool:
    return x is not None and math.isfinite(x)


def table_rows(md: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in md.splitlines()
            if line.startswith("| ") and not line.startswith("| method") and "---" not in line]


def test_main_table(work):
    md, data = run_quick("main_table", work)
    assert set(data["methods"]) == {"mean_listener", "nearest_neighbour", "speaker_mirror", "sequence_regressor",
                                    "realm"}
    for method in data["methods"].values():
        for split in ("test", "ood"):
            for block in ("expression", "pose"):
                m = method[split]["mean"][block]
                assert all(finite(m[k]) for k in ("l1", "fd", "fid_fm", "fid_delta_fm", "rpcc", "var", "var_gt"))
    assert "(ours)" in md and "RLHG" not in md and "paper, ViCo" in md
    assert "mean listener (ours) | test" in md and "REALM (this project's implementation) | ood" in md


def test_ablation(work):
    md, data = run_quick("ablation", work)
    assert len(data["combinations"]) == 8
    for c in data["combinations"].values():
        assert finite(c["mean"]["expression"]["l1"]) and finite(c["mean"]["pose"]["fid_delta_fm"])
    # RM off shares the RM-on model's coarse pathway: pose is identical
    on, off = data["combinations"]["GF=1 RM=1 SA=1"], data["combinations"]["GF=1 RM=0 SA=1"]
    assert on["mean"]["pose"]["l1"] == off["mean"]["pose"]["l1"]


def test_delay_sweep(work):
    md, data = run_quick("delay_sweep", work)
    assert set(data["sweep"]) == {"4", "8", "12"}
    for lag in data["sweep"].values():
        assert set(lag) == {"0", "4", "8", "12"}
        assert all(finite(v["metrics"]["pose"]["rpcc"]) for v in lag.values())
    assert (work / "quick_results" / "delay_sweep.png").stat().st_size > 0
    rows = [r for r in table_rows(md) if r[0] in ("4", "8", "12") and len(r) == 10]  # not the paper's rows
    assert len(rows) == 12 + 4 * len(data["close_lags"])
    for r in rows:  # the table's reaction columns are the JSON's
        cell = data["sweep"][r[0]][r[1]]["seeds"][r[2]]
        assert (r[-1] == "yes") == cell["reacts"] and (r[-4] == "n/a") == (cell["nod"] is None)
    md, data = run_quick("delay_sweep", work, "--seeds", "0")  # the first seed alone: close lags say so
    assert data["seeds"] == [0]
    assert all(set(c["seeds"]) == {"0"} for lag in data["sweep"].values() for c in lag.values())
    assert all(f"lag {lag} →" in data["verdict"] for lag in (4, 8, 12)) and "no other seed was run" in md
    assert ("scored with one seed only" in data["verdict"]) == bool(data["close_lags"])
    assert "the true lag: it equals it in" in data["verdict"]


def test_delay_training_retrains_a_silent_cell_or_says_there_is_none(work, tmp_path):
    if not (work / "quick_results" / "delay_sweep.json").exists():  # it reads the sweep's results
        run_quick("delay_sweep", work)
    md, data = run_quick("delay_training", work)
    assert data["epoch_factor"] == 2 and len(data["cells"]) <= 1
    for cell in data["cells"].values():
        assert not cell["sweep"]["reacts"] and isinstance(cell["longer"]["reacts"], bool)
    rows = [r for r in table_rows(md) if r[0].isdigit()]
    assert [r[2] for r in rows] == ["1", "2"] * len(data["cells"])  # the sweep's stage-I epochs, then twice them
    assert bool(data["cells"]) != ("nothing to retrain" in md)
    with pytest.raises(SystemExit) as stop:
        run_quick("delay_training", work, "--results", str(tmp_path))
    assert stop.value.code == 2


def test_silent_cells_are_those_where_no_seed_reacts():
    sweep = {"4": {"8": {"seeds": {"0": {"reacts": False}, "1": {"reacts": False}}},
                   "4": {"seeds": {"0": {"reacts": True}, "1": {"reacts": False}}}},
             "8": {"0": {"seeds": {"0": {"reacts": True}, "1": {"reacts": True}}}}}
    assert experiment("delay_training").silent_cells(sweep) == [(4, 8)]


def test_gate_analysis(work):
    md, data = run_quick("gate_analysis", work)
    for seed in data["seeds"].values():
        a = seed["gate"]["expression"]["onset_alignment"]
        assert a["onsets"] > 0 and finite(a["chance_mean_abs_offset_frames"]) and 0 <= a["p_chance"] <= 1
        cues = seed["gate"]["cues"]  # against the benchmark's known cue onsets
        assert cues["onsets"] > 0 and 0 <= cues["p_chance"] <= 1
    assert "Gate peaks against the truth's cue onsets: seed 0:" in md
    assert (work / "quick_results" / "gate_trace.png").stat().st_size > 0


def test_blink_analysis(work):
    md, data = run_quick("blink_analysis", work)
    assert set(data["stats"]) == {"ground truth", "without refinement", "unmodulated noise", "REALM"}
    for cond in data["stats"].values():
        assert set(cond) == {"blendshapes", "twin eyelid", "rendered pixels"}
        assert all(finite(s["rate_bpm"]) for s in cond.values())
    assert data["stats"]["ground truth"]["blendshapes"]["blinks"] > 0
    assert len([r for r in table_rows(md) if r[1] in ("blendshapes", "twin eyelid", "rendered pixels")]) == 12


def test_twin_plausibility(work):
    md, data = run_quick("twin_plausibility", work)
    assert len(data["methods"]) == 6
    for r in data["methods"].values():
        assert finite(r["rmse_mean"]) and r["limit_violations"] == 0 and r["rate_violations"] == 0


def test_regressor_ceiling(work):
    md, data = run_quick("regressor_ceiling", work)
    rows = data["rows"]
    gru = [name for name in rows if name.startswith("GRU")]
    assert len(rows) == 8 and len(gru) == 4
    assert all(set(rows[name]) == ({"test", "ood", "train"} if name in gru else {"test", "ood"}) for name in rows)
    assert "GRU regressor, MSE, audio + true cues | train" in md and "median of the listener's draws | test" in md
    assert isinstance(rows["mean of the listener's draws"]["test"]["reacts"], bool)
    assert data["regressor"]["loss"] == "mse"


def test_default_checkpoint_figures_on_a_small_benchmark(tmp_path):
    """train_default_checkpoint's measurements, from the neutral face: split figures against a baseline, the
    listening metrics, stillness on silence and long speech, the bundled speech and the seeds."""
    script = experiment("train_default_checkpoint")
    from policies.baselines import make_baseline
    from policies.realm import RealmPolicy
    from realm_sim.data import synth
    from realm_sim.data.datasets import open_dataset
    synth.generate_dataset(synth.SynthConfig(clips=7, seed=0, duration_s=(10.0, 12.0)), tmp_path / "d")
    dataset = open_dataset(tmp_path / "d")
    policy = RealmPolicy.load()
    baselines = {"mean_listener": make_baseline("mean_listener").fit(dataset, seed=0)}
    test = script.split_figures(policy, baselines, dataset, "test")
    assert set(test["reaction_response"]) == {"nod", "brow_raise", "smile"}
    assert finite(test["realm"]["l1_exp"]) and finite(test["realm"]["coarse_l1_exp"])
    assert finite(test["baselines"]["mean_listener"]["fid_delta_fm_exp"])
    assert test["blinks"]["gt"]["blinks"] > 0 and set(test["drift"]) >= {"max_excursion_deg", "trend_deg"}
    speech = script.speech_figures(policy, dataset)
    assert speech["seeds"]["same_seed_same_output"] is True
    assert speech["bundled_speech"]["nods"]["pauses"] > 0 and finite(speech["bundled_speech"]["blinks_per_minute"])
    assert finite(speech["silence_20s"]["max_excursion_deg"]["yaw"]) and speech["speech_3min"]["seconds"] > 0


def test_react_table(work):
    md, data = run_quick("react_table", work)
    for split in ("test", "ood"):
        table = data["react"][split]
        assert set(table) == {"listener", "mean_listener", "nearest_neighbour", "speaker_mirror", "sequence_regressor",
                              "realm"}
        for name in ("mean_listener", "nearest_neighbour", "speaker_mirror"):  # deterministic: one motion per seed
            assert table[name]["expression"]["frdiv"] == 0
        assert table["realm"]["expression"]["frdiv"] > 0 and finite(table["realm"]["expression"]["frdist"])
    assert "benchmark listener (fresh draws) | test" in md and "appropriate set (its own) | ood" in md


def test_train_models_fills_the_cache_in_worker_processes(tmp_path):
    """train_models.py with --workers 2: every model the suite needs lands in the cache; a rerun trains none."""
    argv, path = sys.argv, list(sys.path)
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        import common
        import train_models

        for expected in (None, 0):
            sys.argv = [str(EXPERIMENTS / "train_models.py"), "--quick", "--work", str(tmp_path), "--workers", "2"]
            common.TRAINED.clear()
            train_models.main()
            assert len(common.TRAINED) == (len(train_models.jobs(tmp_path, common.QUICK)) if expected is None else 0)
        realm_jobs = [j for j in train_models.jobs(tmp_path, common.QUICK) if j[0] is not common.baseline_checkpoint]
        assert len(list((tmp_path / "models").glob("realm_*.pt"))) == len(realm_jobs) == 37
    finally:
        sys.argv, sys.path[:] = argv, path


def test_seeds_option_sets_the_training_seeds_and_refuses_a_repeated_seed(tmp_path, capsys):
    common = experiment("common")
    args = common.parser("x").parse_args(["--quick", "--work", str(tmp_path), "--seeds", "2", "0", "1"])
    assert common.setup(args)[0].seeds == (2, 0, 1)
    assert common.setup(common.parser("x").parse_args(["--quick", "--work", str(tmp_path)]))[0].seeds == (0, 1)
    with pytest.raises(SystemExit) as stop:
        common.setup(common.parser("x").parse_args(["--quick", "--work", str(tmp_path), "--seeds", "0", "0"]))
    assert stop.value.code == 2 and "--seeds: each seed once" in capsys.readouterr().err


def test_delay_verdict_says_whether_the_best_tau_follows_the_lag():
    delay_sweep = experiment("delay_sweep")

    def sweep(best_of_lag):  # per lag, the τ whose models have the smallest onset error, on both seeds
        return {str(lag): {str(t): {"seeds": {s: {"reacts": True, "onset_error_frames": 0.5 if t == best else 2.0,
                                                  "reacting_l1": 1.0} for s in ("0", "1")}}
                           for t in delay_sweep.TAUS} for lag, best in best_of_lag.items()}

    def verdict(best_of_lag):
        s = sweep(best_of_lag)
        best = {str(lag): {seed: delay_sweep.best_tau(s[str(lag)], int(seed)) for seed in ("0", "1")}
                for lag in delay_sweep.LAGS}
        return delay_sweep.verdict(s, best, [])

    text = verdict({lag: lag for lag in delay_sweep.LAGS})
    assert "The best τ follows the true lag: it equals it in 6 of the 6" in text
    assert "lag 8 → τ 8 / 8 (seeds 0 / 1; over the seeds τ 8, onset error 0.50 ± 0.00 frames)" in text
    text = verdict({4: 4, 8: 0, 12: 0})
    assert "The best τ does not follow the true lag: it equals it in 2 of the 6" in text
