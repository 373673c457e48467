"""`realm-sim bench` on a tiny workload: every figure is measured, printed, written to --out and --json, and to
its block of a --docs page; nothing is written where not asked, nor over an existing file without --overwrite."""

from __future__ import annotations

import argparse
import json

from realm_sim.cli import main
from realm_sim.commands.bench import SECTION, update_docs

ROWS = ("REALM, one clip, 1 torch thread", "clips batched", "REALM streaming: compute", "per-frame latency",
        "grounding", "twin, no rendering", "twin + rendering", "render 64×48", "`realm-sim demo` on 1 s")


def test_bench_measures_everything_and_updates_its_block(tmp_path, capsys):
    docs = tmp_path / "BENCHMARKS.md"
    docs.write_text("# Benchmarks\n\n## Twin (issue 2)\n\nother engineers' figures\n")
    out = tmp_path / "bench.json"
    report = tmp_path / "report" / "bench.md"
    args = ["bench", "--seconds", "1", "--size", "64x48", "--batch", "2", "--repeats", "1",
            "--docs", str(docs), "--json", str(out), "--out", str(report)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    for row in ROWS:
        assert row in printed, row
    markdown = report.read_text()
    assert markdown.startswith("# realm-sim bench\n") and "<!-- bench:cpu:begin -->" in markdown
    assert all(row in markdown for row in ROWS)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["BENCHMARKS.md", "bench.json", "bench.md", "report"]
    results = json.loads(out.read_text())
    assert results["frames"] == 30 and results["machine"]["cores"] >= 1
    for key in ("model_cpu", "stream", "ground", "twin", "twin_render", "render", "demo"):
        assert key in results, key
    assert results["model_cpu"]["batch1_1thread"]["fps"] > 0 and results["twin"]["real_time_factor"] > 0
    assert results["demo"]["stages_s"]["simulate + render"] > 0
    text = docs.read_text()
    assert "other engineers' figures" in text and text.count(SECTION) == 1
    assert text.index("## Twin (issue 2)") < text.index(SECTION)
    assert "Command: `realm-sim bench --seconds 1 --size 64x48 --batch 2`" in text
    # A second run replaces its block instead of adding one.
    update_docs(docs, results, "| second run |", argparse.Namespace(seconds=1.0, size="64x48", batch=2))
    text = docs.read_text()
    assert text.count("<!-- bench:cpu:begin -->") == 1 and "| second run |" in text and "other engineers'" in text


def test_bench_refuses_bad_options(tmp_path, capsys):
    assert main(["bench", "--seconds", "0.2"]) == 2
    assert main(["bench", "--seconds", "1e9"]) == 2
    (tmp_path / "binary.md").write_bytes(b"\x00\xff\xfe")
    assert main(["bench", "--docs", str(tmp_path / "binary.md")]) == 2
    assert "binary.md: cannot read the benchmarks page" in capsys.readouterr().err
    assert main(["bench", "--docs", str(tmp_path / "missing.md")]) == 2
    assert "benchmarks page not found" in capsys.readouterr().err


def test_bench_refuses_existing_outputs_before_benchmarking(tmp_path, capsys):
    """An existing --out or --json is kept without --overwrite; a folder, or one file named twice, is refused."""
    for option in ("--out", "--json"):
        path = tmp_path / f"existing{option}"
        path.write_text("the user's file\n")
        assert main(["bench", option, str(path)]) == 2
        assert "exists (pass --overwrite to replace it)" in capsys.readouterr().err
        assert path.read_text() == "the user's file\n"
    assert main(["bench", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    same = str(tmp_path / "same.md")
    assert main(["bench", "--out", same, "--json", same]) == 2
    assert "must be different files" in capsys.readouterr().err
