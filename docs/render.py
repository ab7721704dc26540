"""Render the generated blocks of README.md and docs/*.md from their artefacts.

Every results table in the docs sits between ``<!-- generated:NAME -->`` and
``<!-- /generated:NAME -->`` and is rendered here from a committed artefact: the JSON files the
runs write (``docs/figures/summary.json`` from ``vfi-drake reproduce``, ``docs/results/*.json``)
or the bad-input cases the tests assert (``tests/bad_input_cases.py``). A number typed into a
generated block by hand is overwritten; ``tests/test_docs.py`` fails when a block and its
artefact disagree.

Single figures in prose are inline spans, ``<!-- v ALIAS PATH FORMAT [SCALE] -->text<!-- /v -->``:
the value at ``PATH`` (keys joined by ``.``, list indices as integers) of the artefact ``ALIAS``
(:data:`ARTEFACTS`; ``quietest.`` starts at a benchmark's quietest repetition; ``command`` of a
campaign report is its command, :func:`campaign_command`), times ``SCALE``, formatted with ``FORMAT`` (``format(x, FORMAT)``; ``e1``
writes ``4·10⁻⁴``). The comments are invisible in rendered Markdown.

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
INLINE = re.compile(r"(<!-- v (?P<spec>[^>]*?) -->)(?P<body>.*?)(<!-- /v -->)")

ARTEFACTS = {
    "reproduce": "docs/figures/summary.json",
    "bad_inputs": "tests/bad_input_cases.py",
    "whole_body": "docs/results/whole_body/summary.json",
    "whole_body_run": "docs/results/whole_body/run.json",
    "campaign": "docs/results/campaign/campaign.json",
    "campaign_head": "docs/results/campaign_head/campaign.json",
    "step_latency": "docs/results/step_latency.json",
    "step_latency_before": "docs/results/step_latency_before.json",
    "sim_speed": "docs/results/sim_speed.json",
    "sim_speed_before": "docs/results/sim_speed_before.json",
    "step_floor": "docs/results/step_floor.json",
    "step_floor_before": "docs/results/step_floor_before.json",
    "whole_body_benchmark": "docs/results/whole_body_benchmark.json",
    "campaign_speed": "docs/results/campaign_speed.json",
}


def bad_input_cases():
    """``tests/bad_input_cases.py``, the cases ``tests/test_bad_inputs.py`` asserts."""
    spec = importlib.util.spec_from_file_location("bad_input_cases", ROOT / "tests" / "bad_input_cases.py")
    cases = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bad_input_cases", cases)
    spec.loader.exec_module(cases)
    return cases


def load_json(rel: str) -> dict:
    """A JSON artefact; for ``tests/bad_input_cases.py``, its count of cases (``{"cases": N}``)."""
    if rel.endswith(".py"):
        return {"cases": len(bad_input_cases().CASES)}
    return json.loads((ROOT / rel).read_text())


def exists(rel: str) -> bool:
    return (ROOT / rel).exists()


SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def fmt(value, spec: str) -> str:
    """``format(value, spec)``; ``None`` as a dash; spec ``eN`` as ``m·10ᵏ`` with N decimals."""
    if value is None:
        return "–"
    if re.fullmatch(r"e\d", spec):
        mant, exp = format(value, f".{spec[1]}e").split("e")
        exp = str(int(exp)).translate(SUPERSCRIPT)
        return f"10{exp}" if mant in ("1", "1." + "0" * int(spec[1])) else f"{mant}·10{exp}"
    return format(value, spec)


def lookup(data, path: str):
    """The value at ``path`` (``a.b.0.c``) of nested dicts and lists."""
    for key in path.split("."):
        data = data[int(key)] if isinstance(data, list) else data[key]
    return data


NOT_MEASURED = "not yet measured"


def inline_value(spec: str) -> str:
    """The text of one inline span (module docstring); :data:`NOT_MEASURED` while its artefact
    does not exist."""
    alias, path, form, *scale = spec.split()
    if not exists(ARTEFACTS[alias]):
        return NOT_MEASURED
    data = load_json(ARTEFACTS[alias])
    if path.startswith("quietest."):  # a benchmark's quietest repetition, whichever it is
        path = f"repetitions.{data['quietest']}.{path[len('quietest.'):]}"
    try:
        value = campaign_command(data) if path == "command" and "command" not in data and "params" in data else lookup(data, path)
    except (KeyError, IndexError, TypeError):  # a file of another schema: tests/test_docs.py flags it
        return NOT_MEASURED
    if scale and value is not None:
        value = value * float(scale[0])
    if form == "d":
        value = int(round(value))
    return fmt(value, form)


# --------------------------------------------------------------------------- blocks


def bad_inputs() -> str:
    """The bad-input catalogue (docs/reliability.md) from the cases the tests assert whole."""
    cases = bad_input_cases()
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


# Column formats of the benchmarks' goals tables, by key (a key not listed is shown as it is).
GOAL_FORMATS = {"ratio": (".2f", "×"), "cpu_ratio": (".2f", "×"), "target": (".2f", "×"), "realtime_factor": (".2f", "×"),
                "baseline_episodes_per_min": (".1f", ""), "ours_episodes_per_min": (".1f", "")}
GOAL_HEADERS = {"ours_median_us": "ours median (µs)", "dq_median_us": "DQ median (µs)",
                "peer_median_us": "peer median (µs)", "realtime_factor": "real-time factor",
                "ours_min_distance_mm": "ours min distance (mm)", "peer_min_distance_mm": "peer min distance (mm)",
                "ours_penetrations": "ours penetrations", "peer_penetrations": "peer penetrations",
                "baseline_episodes_per_min": "baseline episodes/min", "ours_episodes_per_min": "ours episodes/min",
                "ours_median_cpu_us": "ours median CPU (µs)", "peer_median_cpu_us": "peer median CPU (µs)",
                "cpu_ratio": "CPU ratio", "ours_violated": "ours violated", "peer_violated": "peer violated"}
GOAL_KEY = ("goal", "method", "run")


def goal_cell(key: str, value) -> str:
    if isinstance(value, list):
        return ", ".join(map(str, value)) or "none"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "–" if value is None else str(value)
    if key in GOAL_FORMATS:
        spec, unit = GOAL_FORMATS[key]
        return fmt(value, spec) + unit
    if key.endswith("_us"):
        return fmt(value, ".0f")
    if key.endswith("_mm"):
        return fmt(value, ".1f")
    return fmt(value, "d") if isinstance(value, int) else fmt(value, ".3g")


def run_line(label: str, data: dict) -> str:
    """``label``: the command, commit and load of one benchmark JSON."""
    load = (data.get("machine") or {}).get("load_avg_1min")
    load = f", 1-min load {load:.1f}" if isinstance(load, (int, float)) else ""
    commit = data.get("commit", "?")
    if isinstance(commit, dict):  # a benchmark of two trees (campaign_speed.py): each side's commit
        commit = ", ".join(f"{side} {str(c)[:12]}" for side, c in commit.items())
    else:
        commit = str(commit)[:12]
    return f"{label}: `{data.get('command', '?')}` at {commit}{load}"


def goals_table(stem: str, section: str = "goals") -> str:
    """A benchmark's ``goals`` (``docs/results/STEM.json``) as a table, columns from the keys the
    goals have; with ``STEM_before.json`` each figure reads ``before → after``, matched by goal,
    method and run."""
    rel, before_rel = f"docs/results/{stem}.json", f"docs/results/{stem}_before.json"
    if not exists(rel):
        return missing(rel)
    after = load_json(rel)
    before = load_json(before_rel) if exists(before_rel) else None
    rows = after.get(section) or []
    keys: list[str] = []
    for g in rows:
        keys += [k for k in g if k not in keys and k != "goal"]
    ident = lambda g: tuple(g.get(k) for k in GOAL_KEY)
    old = {ident(g): g for g in (before or {}).get(section) or []}
    static = {"method", "run", "target", "status"}
    lines = ["| goal | " + " | ".join(GOAL_HEADERS.get(k, k.replace("_", " ")) for k in keys) + " |",
             "|---" * (len(keys) + 1) + "|"]
    for g in rows:
        prev = old.get(ident(g))
        cells = []
        for k in keys:
            now = goal_cell(k, g.get(k))
            if prev is not None and k not in static and k in prev and goal_cell(k, prev[k]) != now:
                now = f"{goal_cell(k, prev[k])} → {now}"
            cells.append(now)
        lines.append(f"| {g.get('goal', '')} | " + " | ".join(cells) + " |")
    lines.append("")
    if before is not None:
        lines.append(run_line("Before", before) + "; after: " + run_line("", after)[2:] + ".")
    else:
        lines.append(run_line("Measured", after) + ".")
    return "\n".join(lines) + "\n"


def missing(rel: str) -> str:
    return f"_Not measured yet: `{rel}` does not exist._\n"


STAGES = [("step_us", "step"), ("kinematics_us", "kinematics"), ("rows_us", "rows"), ("solve_us", "solve"),
          ("post_us", "post")]


def step_breakdown() -> str:
    """Each run of ``step_latency.json``'s quietest repetition: the step's median, p90 and p99 and
    the median of each stage (``VfiDiagnostics.timings_s``), µs, and the ratio to DQ's step."""
    rel = ARTEFACTS["step_latency"]
    if not exists(rel):
        return missing(rel)
    d = load_json(rel)
    reps = d.get("repetitions") or [{}]
    rep = reps[d.get("quietest", 0)] if isinstance(d.get("quietest"), int) and d["quietest"] < len(reps) else reps[0]
    lines = ["| run | DOF | rows | median | p90 | p99 | kinematics | rows | solve | post | ours / DQ (paper's way) |",
             "|---" * 11 + "|"]
    med = lambda r, k: (r.get(k) or {}).get("median")
    for run, r in (rep.get("ours") or {}).items():
        step = r.get("step_us") or {}
        cells = [str(r.get("dof", "–")), str(r.get("rows", "–")), fmt(step.get("median"), ".0f"),
                 fmt(step.get("p90"), ".0f"), fmt(step.get("p99"), ".0f")]
        cells += [fmt(med(r, k), ".0f") for k, _ in STAGES[1:]]
        ratio = r.get("ratio_to_dq_paper")
        cells.append("–" if ratio is None else fmt(ratio, ".2f") + "×")
        lines.append(f"| {run} | " + " | ".join(cells) + " |")
    for name, r in (rep.get("dq") or {}).items():
        if isinstance(r, dict) and "step_us" in r:
            step = r["step_us"]
            lines.append(f"| DQ Robotics, {name} | | 15 | {fmt(step.get('median'), '.0f')} | {fmt(step.get('p90'), '.0f')} | "
                         f"{fmt(step.get('p99'), '.0f')} | | | | | |")
    load = rep.get("load_before")
    lines += ["", run_line("Measured", d) + (f"; this repetition's 1-min load before it {fmt(load, '.1f')}" if isinstance(load, (int, float)) else "")
              + ". Times in µs; p90/p99 on a shared machine include other jobs' preemptions."]
    return "\n".join(lines) + "\n"


def step_floor() -> str:
    """``step_floor.json``: the velocity step's Drake calls and daqp solve alone, against DQ; with
    ``step_floor_before.json`` each figure reads ``before → after``, as in the goals tables."""
    rel = ARTEFACTS["step_floor"]
    if not exists(rel):
        return missing(rel)
    d = load_json(rel)
    b = load_json(ARTEFACTS["step_floor_before"]) if exists(ARTEFACTS["step_floor_before"]) else None

    def cell(get, spec: str, unit: str = "") -> str:
        """A figure of ``d`` (``get(data)``), ``before → after`` where the before file differs."""
        def text(data):
            value = get(data)
            return "–" if value is None else fmt(value, spec) + unit
        now = text(d)
        if b is not None:
            try:
                old = text(b)
            except (KeyError, TypeError):
                return now
            if old != now:
                return f"{old} → {now}"
        return now

    labels = {"drake": "the step's Drake calls alone", "qp": "its daqp solve alone", "step": "the whole velocity step (daqp)",
              "dq": "DQ Robotics' step"}
    lines = ["| timed | median (µs) | p90 (µs) |", "|---|---|---|"]
    for k in (d.get("timings") or {}):
        timed = lambda q, k=k: lambda data: ((data.get("timings") or {})[k] or {}).get(q)
        lines.append(f"| {labels.get(k, k)} | {cell(timed('median'), '.0f')} | {cell(timed('p90'), '.0f')} |")
    top = lambda key: lambda data: data.get(key)
    measured = (run_line("Before", b) + "; after: " + run_line("", d)[2:]) if b is not None else run_line("Measured", d)
    lines += ["", f"Floor (Drake calls + solve) {cell(top('floor_us'), '.0f')} µs = {cell(top('floor_to_dq'), '.2f', '×')} DQ's step; "
              f"the whole step {cell(top('step_to_dq'), '.2f', '×')}; numpy and Python glue {cell(top('numpy_and_python_us'), '.0f')} µs. "
              + measured + "."]
    return "\n".join(lines) + "\n"


WHOLE_BODY_RUNS = [("velocity_cqp", "velocity, CQP"), ("velocity_qp", "velocity, QP"),
                   ("torque_cqp", "torque, CQP"), ("torque_qp", "torque, QP")]


def whole_body_table() -> str:
    """``vfi-drake whole-body``'s runs from docs/results/whole_body/summary.json."""
    if not exists(ARTEFACTS["whole_body"]):
        return f"_Not measured yet: `{ARTEFACTS['whole_body']}` does not exist._\n"
    s = load_json(ARTEFACTS["whole_body"])
    lines = ["| run | simulated | min protected distance (SceneGraph) | penetrating steps | QP fallbacks | "
             "final task error | max cup angle (rad) | joint-limit violation (rad) | median step | respected |",
             "|---" * 10 + "|"]
    for key, label in WHOLE_BODY_RUNS:
        r = s.get(key)
        if r is None:
            continue
        dt = r["control_period_s"]
        lines.append(f"| {label} | {fmt((r['steps'] - 1) * dt, '.0f')} s at {fmt(1 / dt, '.0f')} Hz | "
                     f"{fmt(1e3 * r['min_protected_distance_m'], '.2f')} mm ({r['min_protected_pair'].replace('|', chr(92) + '|')}) | "
                     f"{r['scenegraph_collisions']} of {r['steps']} | {r['qp_failures']} | "
                     f"{fmt(1e3 * r['final_task_error_m'], '.1f')} mm | {fmt(r['max_cup_angle_rad'], '.4f')} | "
                     f"{fmt(r['max_joint_limit_violation_rad'], '.4f')} | {fmt(1e-3 * r['step_time_us_median'], '.1f')} ms | "
                     f"{r['constraints_respected']} |")
    if exists(ARTEFACTS["whole_body_run"]):  # the run's command, commit and machine (runs.reports.provenance)
        p = load_json(ARTEFACTS["whole_body_run"])
        m = p.get("machine") or {}
        modified = f" with {', '.join(p['git_modified'])} modified" if p.get("git_modified") else ""
        load = m.get("load_avg_1min")
        lines += ["", f"Run: `{p['command']}` at commit {p['commit']}{modified} ({m.get('cpu')}, {m.get('cpus')} cores, "
                      f"Drake {m.get('drake')}" + (f", 1-min load {fmt(load, '.1f')} at the start" if isinstance(load, (int, float)) else "")
                      + f"; started {p.get('started_utc')})."]
    return "\n".join(lines) + "\n"


ANGLE_KINDS = {"cone", "joint_limits"}


def signed(value: float, spec: str) -> str:
    return fmt(value, spec).replace("-", "−")


def margin_text(kind: str, value: float) -> str:
    return f"{signed(1e3 * value, '+.3g')} {'mrad' if kind in ANGLE_KINDS else 'mm'}"


CAMPAIGN_FLAGS = ("episodes", "mode", "seed", "workers", "duration", "executor", "solver")


def campaign_command(c: dict) -> str:
    """The ``vfi-drake campaign`` command of a campaign's report, from its ``params`` (the flags
    that set the episodes; ``--out`` and the report flags, which do not, are in its ``run.md``)."""
    p = c["params"]
    return "vfi-drake campaign " + " ".join(f"--{k} {p[k]}" for k in CAMPAIGN_FLAGS if p.get(k) is not None)


def campaign_summary(alias: str) -> str:
    """A campaign's report (``campaign.json``): verdicts per mode, the smallest margins inside the
    guarantee, moving obstacles, fallbacks and throughput."""
    if not exists(ARTEFACTS[alias]):
        return f"_Not measured yet: `{ARTEFACTS[alias]}` does not exist._\n"
    c = load_json(ARTEFACTS[alias])
    modes = list(c["episodes_by_mode"])
    names = {"pass": "pass", "fail": "fail (a guaranteed constraint beyond 1 mm / 1 mrad, or a SceneGraph penetration)",
             "outside_guarantee": "outside Lemma 1's premise",
             "moving_violation": "moving obstacle violated (beyond Lemma 1, reported apart)", "crash": "crash"}
    lines = ["| verdict | " + " | ".join(f"{m} ({c['episodes_by_mode'][m]})" for m in modes) + " |",
             "|---" * (len(modes) + 1) + "|"]
    for v, label in names.items():
        lines.append(f"| {label} | " + " | ".join(str(c["verdicts"][m].get(v, 0)) for m in modes) + " |")
    g = c["within_guarantee"]
    margins = ", ".join(f"{k} {margin_text(k, v)}" for k, v in sorted(g["min_margin_by_constraint_kind"].items(),
                                                                        key=lambda kv: kv[1]))
    mv = c["moving_obstacles"]
    q = c["qp_failures"]
    stream = c.get("stream") or {}
    ran = stream.get("episodes_this_session", c["episodes"])
    wall = c.get("wall_time_s")
    rate = f"{fmt(wall, '.0f')} s wall for {ran} episodes, {fmt(60 * ran / wall, '.1f')} episodes/min" if wall else "wall time not recorded"
    t = c.get("timing", {})
    steps = "; ".join(f"{m} median step {fmt(t[m]['median_step_ms'], '.1f')} ms" for m in modes if m in t)
    lines += ["",
              f"{c['episodes']} episodes of `{campaign_command(c)}` at commit {c['machine']['git_commit']} "
              f"({c['machine']['cpu']}, {c['machine']['cpus']} cores): **{c['crashes']} crashes, {g['with_penetrations']} episodes with a "
              f"SceneGraph penetration, {g['with_violations']} with a violation beyond 1 mm / 1 mrad** of the constraints "
              f"Lemma 1 covers ({g['episodes']} episodes within its premise). Smallest margins by kind: {margins}; "
              f"closest scene pair {fmt(1e3 * g['scene_min_distance_m'], '.5f')} mm apart "
              f"(d_safe {fmt(1e3 * c['scene_collision']['d_safe_m'], '.0f')} mm). Moving obstacles: "
              f"{mv['with_violations']} of {mv['episodes']} episodes violated"
              + (f" (worst {signed(1e3 * mv['min_margin_m'], '.1f')} mm)" if mv.get("min_margin_m") is not None else "")
              + f". QP fallback: {q['fallback_steps']} steps in {q['episodes_with_fallback']} episodes "
              f"({q['fallback_episodes_safe']} of them safe); eq. (3)'s box relaxed on {q['eq3_relaxed_steps']} steps "
              f"of {q['episodes_with_eq3_relaxed']} torque episodes; the Clarabel retry on {q['qp_retry_steps']} steps "
              f"of {q['episodes_with_qp_retry']} episodes; only the moving rows softened on {q['moving_softened_steps']} "
              f"steps of {q['episodes_with_moving_softened']} episodes. {rate}; {steps}."]
    return "\n".join(lines) + "\n"


#: The benchmarks whose goals are rendered as tables (``docs/results/STEM.json``, and
#: ``STEM_before.json`` for ``before → after`` where it exists).
GOAL_STEMS = ("step_latency", "sim_speed", "whole_body_benchmark", "campaign_speed")

BLOCKS: dict[str, Callable[[], str]] = {
    "bad-inputs": bad_inputs,
    "reproduce": reproduce_table,
    "whole-body": whole_body_table,
    "campaign": lambda: campaign_summary("campaign"),
    "campaign-head": lambda: campaign_summary("campaign_head"),
    **{f"goals-{stem}": (lambda stem=stem: goals_table(stem))
       for stem in GOAL_STEMS},
    "goals-step_latency-interleaved": lambda: goals_table("step_latency", "goals_interleaved"),
    "step-breakdown": step_breakdown,
    "step-floor": step_floor,
}

FILES = ["README.md", "docs/reliability.md", "docs/collisions.md", "docs/hardware.md", "benchmarks/README.md"]


def render(text: str) -> str:
    """``text`` with every known generated block and inline span re-rendered."""
    def sub(m: re.Match) -> str:
        name = m.group("name")
        if name not in BLOCKS:
            raise KeyError(f"generated block {name!r} has no renderer (known: {sorted(BLOCKS)})")
        return m.group(1) + BLOCKS[name]() + m.group(4)

    text = BLOCK.sub(sub, text)
    return INLINE.sub(lambda m: m.group(1) + inline_value(m.group("spec")) + m.group(4), text)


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
        for m in INLINE.finditer(text):
            if m.group("body") != inline_value(m.group("spec")):
                line = text.count("\n", 0, m.start()) + 1
                out.append(f"{rel}:{line}:v {m.group('spec')}")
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
    if str(ROOT) not in sys.path:  # run as a script from any directory: the bad-input cases import vfi_drake
        sys.path.insert(0, str(ROOT))
    sys.exit(main(sys.argv[1:]))
