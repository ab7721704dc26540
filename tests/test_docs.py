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


def test_a_changed_figure_makes_its_block_stale(render, monkeypatch):
    original = render.load_json

    def changed(rel):
        data = copy.deepcopy(original(rel))
        first = next(iter(data.values())) if isinstance(data, dict) else None
        if isinstance(first, dict):
            for key, value in first.items():
                if isinstance(value, float):
                    first[key] = value * 1.5 + 1.0
                    break
        return data

    monkeypatch.setattr(render, "load_json", changed)
    stale = render.stale()
    json_blocks = [name for name, fn in render.BLOCKS.items() if "load_json" in fn.__code__.co_names]
    assert json_blocks, "no block is rendered from a JSON artefact"
    for name in json_blocks:
        assert any(s.endswith(f":{name}") for s in stale), f"{name} does not follow its JSON"


def test_the_bad_input_table_shows_the_asserted_messages(render):
    text = (ROOT / "docs" / "reliability.md").read_text()
    assert "`scenario.controller.eta = -0.36: must be > 0`" in text
