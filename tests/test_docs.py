"""The docs' generated blocks agree with their artefacts (docs/render.py), and a block follows
its artefact: change a figure in the JSON without re-rendering and this fails."""

from __future__ import annotations

import copy
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def render():
    spec = importlib.util.spec_from_file_location("docs_render", ROOT / "docs" / "render.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_generated_block_is_up_to_date(render):
    assert render.stale() == [], "run: python docs/render.py"


def test_every_block_in_the_docs_has_a_renderer_and_every_renderer_a_block(render):
    used = set()
    for rel in render.FILES:
        path = ROOT / rel
        if path.exists():
            used |= {m.group("name") for m in render.BLOCK.finditer(path.read_text())}
    assert used == set(render.BLOCKS)


def shifted(data):
    """``data`` with every number (not bools) moved far enough to change any rendering of it, and
    every string changed."""
    if isinstance(data, dict):
        return {k: shifted(v) for k, v in data.items()}
    if isinstance(data, list):
        return [shifted(v) for v in data]
    if isinstance(data, str):
        return "*" + data + "*"  # both ends: a truncated rendering (``.7s``) changes too
    if isinstance(data, bool) or not isinstance(data, (int, float)):
        return data
    return type(data)(data * 3 + 7) if isinstance(data, int) else data * 3.0 + 7.0


def test_a_changed_figure_makes_its_block_and_its_spans_stale(render, monkeypatch):
    """Every block rendered from JSON, and every inline figure, follows its artefact: with every
    number of every artefact changed, each of them is out of date."""
    original = render.load_json
    monkeypatch.setattr(render, "load_json", lambda rel: shifted(original(rel)))
    stale = set(render.stale())
    json_blocks = {name for name, fn in render.BLOCKS.items() if name != "bad-inputs"}
    assert json_blocks, "no block is rendered from a JSON artefact"
    for rel in render.FILES:
        path = ROOT / rel
        if not path.exists():
            continue
        text = path.read_text()
        for m in render.BLOCK.finditer(text):
            name = m.group("name")
            if name in json_blocks and not m.group("body").startswith("_Not measured yet"):
                assert f"{rel}:{name}" in stale, f"{rel}: block {name} does not follow its JSON"
        for m in render.INLINE.finditer(text):
            if not render.exists(render.ARTEFACTS[m.group("spec").split()[0]]):
                continue  # "not yet measured" until its artefact is committed
            line = text.count("\n", 0, m.start()) + 1
            assert f"{rel}:{line}:v {m.group('spec')}" in stale, f"{rel}:{line}: {m.group('spec')} does not follow its JSON"


def test_every_inline_figure_whose_artefact_exists_is_found_in_it(render):
    """"not yet measured" only while the artefact is absent: a path the file does not have (a
    typo, or a schema that changed) fails here instead of rendering silently."""
    for rel in render.FILES:
        path = ROOT / rel
        if path.exists():
            for m in render.INLINE.finditer(path.read_text()):
                if render.exists(render.ARTEFACTS[m.group("spec").split()[0]]):
                    assert render.inline_value(m.group("spec")) != render.NOT_MEASURED, f"{rel}: {m.group('spec')}"


def test_every_inline_figure_names_a_known_artefact(render):
    for rel in render.FILES:
        path = ROOT / rel
        if path.exists():
            for m in render.INLINE.finditer(path.read_text()):
                assert m.group("spec").split()[0] in render.ARTEFACTS, m.group("spec")


SYNTHETIC_GOALS = {
    "command": "python benchmarks/whole_body.py --json x.json", "commit": "abc1234", "machine": {"load_avg_1min": 1.25},
    "goals": [{"goal": "whole body ≤ 1× mink", "run": "velocity/daqp", "ours_median_us": 310.4, "peer_median_us": 350.0,
               "ratio": 0.8869, "target": 1.0, "status": "met", "ours_min_distance_mm": 9.02,
               "peer_min_distance_mm": -13.1, "ours_penetrations": 0, "peer_penetrations": 41}],
}


def test_a_goals_table_takes_its_columns_from_the_file(render, monkeypatch, tmp_path):
    """A benchmark JSON that appears later (here a synthetic one) renders with the columns its
    goals have, before → after where a *_before.json exists, and a missing one says so."""
    (tmp_path / "docs" / "results").mkdir(parents=True)
    monkeypatch.setattr(render, "ROOT", tmp_path)
    assert render.goals_table("whole_body_benchmark").startswith("_Not measured yet")
    import json
    (tmp_path / "docs/results/whole_body_benchmark.json").write_text(json.dumps(SYNTHETIC_GOALS))
    table = render.goals_table("whole_body_benchmark")
    assert table.splitlines()[0] == ("| goal | run | ours median (µs) | peer median (µs) | ratio | target | status | "
                                     "ours min distance (mm) | peer min distance (mm) | ours penetrations | peer penetrations |")
    assert "| whole body ≤ 1× mink | velocity/daqp | 310 | 350 | 0.89× | 1.00× | met | 9.0 | -13.1 | 0 | 41 |" in table
    assert "at abc1234, 1-min load 1.2" in table or "at abc1234, 1-min load 1.3" in table
    before = json.loads(json.dumps(SYNTHETIC_GOALS))
    before["goals"][0].update(ours_median_us=7200.0, ratio=20.6, status="not met")
    (tmp_path / "docs/results/whole_body_benchmark_before.json").write_text(json.dumps(before))
    table = render.goals_table("whole_body_benchmark")
    assert "| 7200 → 310 | 350 | 20.60× → 0.89× | 1.00× | met |" in table
    assert table.splitlines()[-1].startswith("Before: `python benchmarks/whole_body.py")


def test_the_bad_input_table_shows_the_asserted_messages(render):
    text = (ROOT / "docs" / "reliability.md").read_text()
    assert "`scenario.controller.eta = -0.36: must be > 0`" in text


def test_a_two_tree_benchmark_names_both_commits(render):
    """campaign_speed.py measures this tree against a baseline tree: its ``commit`` is one per side."""
    data = {"command": "python benchmarks/campaign_speed.py", "commit": {"ours": "a" * 40, "baseline": "b" * 40}}
    assert render.run_line("Measured", data) == f"Measured: `python benchmarks/campaign_speed.py` at ours {'a' * 12}, baseline {'b' * 12}"


def test_the_whole_body_table_names_its_runs_command_commit_and_machine(render, monkeypatch, tmp_path):
    """``vfi-drake whole-body`` writes ``run.json`` (``runs.reports.provenance``) beside its
    summary; the table then says which command, commit and machine its figures come from."""
    import json

    from vfi_drake.runs.reports import provenance
    from vfi_drake.runs.whole_body import command_line

    results = tmp_path / "docs" / "results" / "whole_body"
    results.mkdir(parents=True)
    (results / "summary.json").write_text((ROOT / render.ARTEFACTS["whole_body"]).read_text())
    monkeypatch.setattr(render, "ROOT", tmp_path)
    assert "Run:" not in render.whole_body_table()
    p = provenance(command_line(["velocity", "torque"], Path("out")))
    assert p["command"] == "vfi-drake whole-body --mode both --out out" and p["machine"]["cpus"] >= 1
    p.update(commit="abc1234", git_modified=[])
    p["machine"].update(cpu="Some CPU", cpus=2, drake="1.51.1", load_avg_1min=0.84)
    (results / "run.json").write_text(json.dumps(p))
    last = render.whole_body_table().splitlines()[-1]
    assert last.startswith("Run: `vfi-drake whole-body --mode both --out out` at commit abc1234 (Some CPU, 2 cores, "
                           "Drake 1.51.1, 1-min load 0.8 at the start; started "), last


def test_every_results_json_is_rendered_or_named_as_a_file(render):
    """Issue 20: a figure changed in any results JSON without updating the docs fails a test. That
    holds for the JSON files ``docs/render.py`` reads (its ``ARTEFACTS``, and the ``*_before.json``
    of each goals table): their blocks and spans go stale. Every other JSON under ``docs/results``
    must be named in the docs as a file (a path or a glob in backticks), whose figures the docs do
    not quote — so a new results file is either rendered or listed here."""
    import fnmatch
    import re

    read = set(render.ARTEFACTS.values()) | {f"docs/results/{stem}_before.json" for stem in render.GOAL_STEMS}
    named = set()
    for rel in render.FILES:
        path = ROOT / rel
        if path.exists():
            named |= set(re.findall(r"`((?:docs/)?results/[^`\s]+\.json)`", path.read_text()))
    # a file's own name or a glob of a family (`sim_speed_ab_*.json`), not the directory's `*.json`
    named = {n if n.startswith("docs/") else "docs/" + n for n in named if not n.rsplit("/", 1)[-1].startswith("*")}
    for path in sorted((ROOT / "docs" / "results").rglob("*.json")):
        rel = path.relative_to(ROOT).as_posix()
        assert rel in read or any(fnmatch.fnmatch(rel, n) for n in named), f"{rel}: neither rendered nor named in the docs"


def test_every_test_the_docs_name_exists(render):
    """The docs name the tests that pin their figures: each ``tests/FILE.py::NAME`` is a test of
    that file, and each bare ``test_…`` name is a test (or a test file) somewhere in ``tests/``."""
    import re

    sources = {p.relative_to(ROOT).as_posix(): p.read_text() for p in (ROOT / "tests").glob("*.py")}
    defined = lambda name, text: re.search(rf"^\s*def {name}\(", text, re.MULTILINE) is not None
    for rel in render.FILES:
        path = ROOT / rel
        if not path.exists():
            continue
        text = path.read_text()
        for file, name in re.findall(r"(tests/\w+\.py)::(test_\w+)", text):
            assert file in sources and defined(name, sources[file]), f"{rel}: {file}::{name} does not exist"
        for name in set(re.findall(r"\b(test_\w+)", text)):
            assert f"tests/{name}.py" in sources or any(defined(name, s) for s in sources.values()), f"{rel}: {name} does not exist"
