"""The experiments' --quick modes: each writes its markdown table and JSON, with finite values and the right rows.

They share one cache folder, so the models trained by one script are reused by the next (as in full mode).
Who wins is not asserted: at this scale the numbers mean nothing.
"""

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


def run_quick(name: str, work: Path) -> tuple[str, dict]:
    argv, path = sys.argv, list(sys.path)
    sys.argv = [str(EXPERIMENTS / f"{name}.py"), "--quick", "--work", str(work)]
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        runpy.run_path(str(EXPERIMENTS / f"{name}.py"), run_name="__main__")
    finally:
        sys.argv, sys.path[:] = argv, path
    results = work / "quick_results"
    md = (results / f"{name}.md").read_text()
    assert md.startswith("# ") and "Command: `python " in md and "--quick" in md and "Wall time:" in md
    return md, json.loads((results / f"{name}.json").read_text())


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


def test_gate_analysis(work):
    md, data = run_quick("gate_analysis", work)
    for seed in data["seeds"].values():
        a = seed["gate"]["expression"]["onset_alignment"]
        assert a["onsets"] > 0 and finite(a["chance_mean_abs_offset_frames"]) and 0 <= a["p_chance"] <= 1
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


@pytest.fixture(scope="module")
def default_checkpoint_on_small_benchmark(tmp_path_factory):
    """train_default_checkpoint (the module), a 7-clip synthetic benchmark and the default checkpoint's rollouts
    of its test split."""
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        import train_default_checkpoint
    finally:
        sys.path.remove(str(EXPERIMENTS))
    from policies.realm import RealmPolicy
    from realm_sim import synth
    from realm_sim.datasets import open_dataset
    data = tmp_path_factory.mktemp("default_checkpoint") / "d"
    synth.generate_dataset(synth.SynthConfig(clips=7, seed=0, duration_s=(8.0, 10.0)), data)
    dataset = open_dataset(data)
    return train_default_checkpoint, dataset, train_default_checkpoint.rollouts(RealmPolicy.load(), dataset, "test")


def test_default_checkpoint_oracle_references(default_checkpoint_on_small_benchmark):
    """The benchmark's own listener redrawn: the median beats one draw on L1, a draw has about the truth's
    variance, and mixes of the two lie between them."""
    from realm_sim import metrics
    script, dataset, predictions = default_checkpoint_on_small_benchmark
    ref = script.oracle_references(predictions, dataset, "test", draws=6)
    truth_var = metrics.temporal_variance([c.listener_motion.expression for c in dataset.clips("test")])
    sweep = ref.pop("realm_with_sampled_blinks_and_gaze_excursions")
    l1 = {k: v["l1_exp"] for k, v in ref.items() if k != "draws"}
    var = {k: v["var_exp"] for k, v in ref.items() if k != "draws"}
    assert list(sweep) == [str(s) for s in script.REALM_GAZE_SHARES]
    sweep_var = [var["realm_with_sampled_blinks"]] + [v["var_exp"] for v in sweep.values()]
    assert sweep_var == sorted(sweep_var)  # larger gaze excursions, more variance
    assert 0.5 * truth_var < var["sample"] < 2.0 * truth_var and var["conditional_mean"] < var["sample"]
    assert l1["conditional_median"] < l1["median_with_sampled_blinks"] < l1["median_with_sampled_blinks_and_half_gaze"]
    assert l1["median_with_sampled_blinks_and_half_gaze"] < l1["median_with_sampled_blinks_and_gaze"] < l1["sample"]
    assert var["conditional_median"] < var["median_with_sampled_blinks"] < var["median_with_sampled_blinks_and_gaze"]
    assert all(math.isfinite(v) for v in list(l1.values()) + list(var.values()) + [v["l1_exp"] for v in sweep.values()])


def test_default_checkpoint_channel_groups_add_up(default_checkpoint_on_small_benchmark):
    """The per-group parts of L1 add up to the L1, the truth's variance shares to 1, and blinks are counted."""
    from realm_sim import metrics
    script, dataset, predictions = default_checkpoint_on_small_benchmark
    groups = script.channel_groups(predictions, dataset, "test")
    gt = [c.listener_motion.expression for c in dataset.clips("test")]
    assert sum(g["l1_exp_part"] for g in groups.values()) == pytest.approx(
        metrics.l1([p.expression for p in predictions], gt))
    assert sum(g["truth_variance_share"] for g in groups.values()) == pytest.approx(1.0)
    truth_blinks = sum(len(c.truth["blinks"]) for c in dataset.clips("test"))
    assert 0 < groups["blinks"]["truth_blinks"] <= truth_blinks and groups["blinks"]["model_blinks"] >= 0
