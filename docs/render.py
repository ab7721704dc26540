"""Render the generated blocks of README.md and docs/*.md from their artefacts.

Every results table in the docs sits between ``<!-- generated:NAME -->`` and
``<!-- /generated:NAME -->`` and is rendered here from a committed artefact: the JSON files the
runs write (``docs/figures/summary.json`` from ``vfi-drake reproduce``, ``docs/results/*.json``)
or the bad-input cases the tests assert (``tests/bad_input_cases.py``). A number typed into a
generated block by hand is overwritten; ``tests/test_docs.py`` fails when a block and its
artefact disagree.

    python docs/render.py           # rewrite every block
    python docs/render.py --check   # exit 1 and name the blocks that are out of date
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- generated:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /generated:(?P=name) -->)", re.DOTALL)


def load_json(rel: str) -> dict:
    return json.loads((ROOT / rel).read_text())


def fmt(value, spec: str) -> str:
    return "–" if value is None else format(value, spec)


# --------------------------------------------------------------------------- blocks


def bad_inputs() -> str:
    """The bad-input catalogue (docs/reliability.md) from the cases the tests assert whole."""
    spec = importlib.util.spec_from_file_location("bad_input_cases", ROOT / "tests" / "bad_input_cases.py")
    cases = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bad_input_cases", cases)
    spec.loader.exec_module(cases)
    lines = ["| Bad input | Example | Rejected with |", "|---|---|---|"]
    for c in cases.CASES:
        msg = c.expected
        if c.pattern:
            msg = msg.replace("\\.?", "").replace("\\S+", "…").replace("\\S*", "…").replace(".*", "…")
            msg = re.sub(r"\\(.)", r"\1", msg.replace("\\n", " "))
        msg = re.sub(r"\[('[^']*', ){4,}'[^']*'\]", "[…]", msg)  # long name lists
        msg = " ".join(msg.split())
        lines.append(f"| {c.title} | {c.example} | {c.error}: `{msg}` |")
    return "\n".join(lines) + "\n"


def reproduce_table() -> str:
    """The paper's experiment, QP vs CQP at both levels, from docs/figures/summary.json."""
    s = load_json("docs/figures/summary.json")
    cols = [("final_task_error_m", "task error (m)", ".2e"), ("max_cup_angle_rad", "max cup angle (rad)", ".4f"),
            ("min_plane_distance_m", "min plane distance (m)", ".4f"),
            ("min_torso_arm_distance_m", "torso–arm (m)", ".4f"),
            ("max_joint_limit_violation_rad", "joint-limit violation (rad)", ".4f"),
            ("scenegraph_collisions", "SceneGraph collision steps", "d"), ("qp_failures", "QP failures", "d"),
            ("constraints_respected", "respected", "")]
    lines = ["| run | " + " | ".join(h for _, h, _ in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for run, r in s.items():
        cells = [str(r[k]) if f == "" else fmt(r[k], f) for k, _, f in cols]
        lines.append(f"| {run} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


BLOCKS: dict[str, Callable[[], str]] = {
    "bad-inputs": bad_inputs,
    "reproduce": reproduce_table,
}

FILES = ["README.md", "docs/reliability.md", "docs/collisions.md", "docs/hardware.md", "benchmarks/README.md"]


def render(text: str) -> str:
    """``text`` with every known generated block re-rendered."""
    def sub(m: re.Match) -> str:
        name = m.group("name")
        if name not in BLOCKS:
            raise KeyError(f"generated block {name!r} has no renderer (known: {sorted(BLOCKS)})")
        return m.group(1) + BLOCKS[name]() + m.group(4)

    return BLOCK.sub(sub, text)


def stale() -> list[str]:
    """``file:block`` of every generated block whose text differs from its rendering."""
    out = []
    for rel in FILES:
        path = ROOT / rel
        if not path.exists():
            continue
        text = path.read_text()
        for m in BLOCK.finditer(text):
            if m.group("body") != BLOCKS[m.group("name")]():
                out.append(f"{rel}:{m.group('name')}")
    return out


def main(argv: list[str]) -> int:
    if "--check" in argv:
        bad = stale()
        for b in bad:
            print(f"out of date: {b} (run python docs/render.py)")
        return 1 if bad else 0
    for rel in FILES:
        path = ROOT / rel
        if path.exists():
            text = path.read_text()
            new = render(text)
            if new != text:
                path.write_text(new)
                print(f"rendered {rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
