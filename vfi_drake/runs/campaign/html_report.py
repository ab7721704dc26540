"""The campaign's HTML page: the verdict table, histograms of the worst margin per constraint
kind, each episode's tightest margin against its difficulty (approach speed, obstacle speed,
gains, start speed) and the worst episodes with their replay commands and Meshcat recordings.

The page is computed from the report and the stream's records only; the figures are matplotlib
PNGs embedded as base64, so the page is one self-contained file.
"""

from __future__ import annotations

import base64
import html
import io
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: figures are rendered to PNG bytes
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vfi_drake.runs.campaign.params import ANGLE_KINDS, MOVING_KINDS, TOL_M, TOL_RAD  # noqa: E402
from vfi_drake.runs.campaign.report import replay_command  # noqa: E402
from vfi_drake.runs.campaign.scoring import run_episode  # noqa: E402
from vfi_drake.runs.campaign.stream import VERDICTS  # noqa: E402

#: How many of the tightest episodes the page lists.
WORST_LISTED = 10
_MODE_COLOUR = {"velocity": "tab:blue", "torque": "tab:orange"}


def _unit(kind: str) -> tuple[float, str]:
    """Scale from the margin's SI unit to the page's, and the page's unit."""
    return (1e3, "mrad") if kind in ANGLE_KINDS else (1e3, "mm")


def tightest(record: dict) -> tuple[str | None, float]:
    """The static constraint kind whose worst margin, in tolerances (1 mm, 1 mrad), is the
    smallest in this episode, and that many tolerances (``inf`` for a crash)."""
    best, value = None, np.inf
    for kind, m in record.get("margin_by_kind", {}).items():
        if kind in MOVING_KINDS or m is None or not np.isfinite(m):
            continue
        v = m / (TOL_RAD if kind in ANGLE_KINDS else TOL_M)
        if v < value:
            best, value = kind, float(v)
    return best, value


def worst_episodes(records: list[dict], n: int = WORST_LISTED) -> list[dict]:
    """The ``n`` episodes closest to violating a static constraint (crashes first)."""
    return sorted(records, key=lambda r: (("crash" not in r), tightest(r)[1], r["seed"]))[:n]


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _symlog_edges(values: np.ndarray, n: int = 40) -> np.ndarray:
    """Bin edges evenly spaced on a symlog axis (linear within ±1, logarithmic beyond): margins
    near zero, where violations begin, get bins as fine as 0.1 mm or mrad; large ones coarse."""
    f = lambda v: np.sign(v) * np.log10(1.0 + np.abs(v))  # noqa: E731
    g = lambda y: np.sign(y) * (10.0 ** np.abs(y) - 1.0)  # noqa: E731
    lo, hi = f(min(float(np.min(values)), -1.5)), f(float(np.max(values)) * 1.05 + 1e-9)
    return g(np.linspace(lo, hi, n + 1))


def _histograms(records: list[dict]) -> str:
    kinds = sorted({k for r in records for k in r.get("margin_by_kind", {})})
    if not kinds:
        return ""
    cols = 3
    rows = int(np.ceil(len(kinds) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.0 * rows), squeeze=False)
    for ax, kind in zip(axes.flat, kinds):
        scale, unit = _unit(kind)
        per_mode = {mode: np.array([r["margin_by_kind"][kind] for r in records
                                    if r["mode"] == mode and kind in r.get("margin_by_kind", {})], float) * scale
                    for mode in ("velocity", "torque")}
        per_mode = {m: v[np.isfinite(v)] for m, v in per_mode.items()}
        every = np.concatenate(list(per_mode.values()))
        if not len(every):
            ax.axis("off")
            continue
        edges = _symlog_edges(every)
        for mode, v in per_mode.items():
            if len(v):
                ax.hist(v, bins=edges, alpha=0.6, color=_MODE_COLOUR[mode], label=f"{mode} ({len(v)})")
        ax.axvline(-1.0, color="red", ls="--", lw=1)  # the referee's tolerance: −1 mm / −1 mrad
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_yscale("log")
        ax.set_ylim(bottom=0.7)
        ax.set_title(kind + (" (moving, beyond Lemma 1)" if kind in MOVING_KINDS else "")
                     + f": min {float(np.min(every)):+.3f} {unit}", fontsize=9)
        ax.set_xlabel(f"worst margin in the episode [{unit}]", fontsize=8)
        ax.set_ylabel("episodes", fontsize=8)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(kinds):]:
        ax.axis("off")
    fig.suptitle("Worst margin per episode and constraint kind (red: −1 mm / −1 mrad, the violation threshold)",
                 fontsize=10)
    fig.tight_layout()
    return _png(fig)


def _difficulty_plots(records: list[dict]) -> str:
    ok = [r for r in records if "difficulty" in r]
    if not ok:
        return ""
    panels = [
        ("approach speed of the tightest constraint [m/s or rad/s]", lambda r: r["difficulty"]["approach_speed"],
         lambda r: tightest(r)[1], "tightest static margin [mm or mrad]"),
        ("moving obstacle's mean speed [m/s]", lambda r: r["difficulty"]["obstacle_speed_m_s"],
         lambda r: r["margin_by_kind"].get("moving_sphere", np.nan) * 1e3, "moving sphere's worst margin [mm]"),
        ("η₁ (torque) / η (velocity)",
         lambda r: r["difficulty"]["eta1"] if r["mode"] == "torque" else r["difficulty"]["eta"],
         lambda r: tightest(r)[1], "tightest static margin [mm or mrad]"),
        ("initial joint speed [rad/s]", lambda r: r["difficulty"]["initial_speed_rad_s"],
         lambda r: tightest(r)[1], "tightest static margin [mm or mrad]"),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 3.4))
    for ax, (xlabel, fx, fy, ylabel) in zip(axes, panels):
        for mode in ("velocity", "torque"):
            pts = np.array([(fx(r), fy(r)) for r in ok if r["mode"] == mode], float).reshape(-1, 2)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts):
                ax.scatter(pts[:, 0], pts[:, 1], s=8, alpha=0.6, color=_MODE_COLOUR[mode], label=mode)
        ax.axhline(-1.0, color="red", ls="--", lw=1)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle("Margin against the episode's difficulty", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def record_worst(records: list[dict], params: dict, out_dir: str | Path, n: int) -> dict[int, dict]:
    """Replay the ``n`` worst episodes here with Meshcat into ``out_dir/episode_SEED.html``;
    per seed the recording's path and whether its trajectory is the streamed one bit for bit."""
    out = {}
    for r in worst_episodes(records, n):
        path = Path(out_dir) / f"episode_{r['seed']}.html"
        again = run_episode(int(r["seed"]), params["mode"], params.get("duration"), html=path,
                            solver=params.get("solver"))
        out[int(r["seed"])] = {"path": str(path), "identical": again.get("trajectory_sha256") == r.get("trajectory_sha256")}
    return out


def _esc(x) -> str:
    return html.escape(str(x))


def render_html(report: dict, records: list[dict], recordings: dict[int, dict] | None = None,
                page_dir: Path | None = None) -> str:
    """The page as a string (``recordings``: from :func:`record_worst`; links are relative to
    ``page_dir``)."""
    params, machine = report["params"], report.get("machine", {})
    stream = report.get("stream", {})
    wall, done = report.get("wall_time_s"), stream.get("episodes_this_session")
    timing = (f"wall {wall:.0f} s for {done} episodes this session ({60.0 * done / wall:.1f} episodes/min)"
              if wall and done else "wall time not recorded (report rebuilt from the stream)")
    cmd = (f"vfi-drake campaign --episodes {params['episodes']} --mode {params['mode']} --seed {params['seed']} "
           f"--workers {params['workers']} --executor {params.get('executor', 'local')}"
           + (f" --duration {params['duration']}" if params.get("duration") is not None else "")
           + (f" --solver {params['solver']}" if params.get("solver") is not None else ""))
    moving = "".join(f"; seed {v['seed']} ({_esc(v['mode'])}, {v['worst_margin_m'] * 1e3:+.1f} mm, "
                     f"<code>{_esc(v['replay'])}</code>)" for v in report["moving_obstacles"]["violations"])
    missing = (f"; <b>{stream['episodes_missing']} of the {params['episodes']} planned episodes not run</b>"
               if stream.get("episodes_missing") else "")
    head = "".join(f"<th>{_esc(v)}</th>" for v in VERDICTS)
    body = "".join(f"<tr><th>{_esc(m)}</th>" + "".join(f"<td class='{v if n and v != 'pass' else ''}'>{n}</td>"
                                                         for v, n in counts.items()) + "</tr>"
                   for m, counts in report["verdicts"].items())
    w = report["within_guarantee"]
    margins = "".join(f"<tr><td>{_esc(k)}</td><td>{v * _unit(k)[0]:+.4f} {_unit(k)[1]}</td></tr>"
                      for k, v in sorted(report["min_margin_by_constraint_kind"].items()))
    mv = report["moving_obstacles"]
    rows = []
    recordings = recordings or {}
    for r in worst_episodes(records):
        kind, tol = tightest(r)
        rec = recordings.get(int(r["seed"]))
        if rec is None:
            candidate = (page_dir or Path(".")) / f"episode_{r['seed']}.html"
            rec = {"path": str(candidate), "identical": None} if candidate.exists() else None
        link = "—"
        if rec is not None:
            same = {True: " (bit-identical replay)", False: " (replay DIFFERS)", None: ""}[rec["identical"]]
            if rec.get("path") is None:  # replayed and checked, its recording not kept with the page
                link = f"recording not kept: its replay command writes it{same}"
            else:
                rel = os.path.relpath(rec["path"], page_dir) if page_dir is not None else rec["path"]
                link = f"<a href='{_esc(rel)}'>recording</a>{same}"
        rows.append(f"<tr><td>{r['seed']}</td><td>{_esc(r['mode'])}</td><td>{_esc(r.get('verdict', ''))}</td>"
                    f"<td>{_esc(kind)}</td><td>{tol:+.4f}</td><td>{r.get('fallback_steps', '')}</td>"
                    f"<td><code>{_esc(replay_command(params, r['seed']))}</code></td><td>{link}</td></tr>")
    hist, diff = _histograms(records), _difficulty_plots(records)
    img = lambda b64: f"<img src='data:image/png;base64,{b64}'>" if b64 else "<p>no episodes</p>"  # noqa: E731
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>vfi-drake campaign: {report['episodes']} episodes</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:1em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}}.fail,.crash{{background:#f88}}
.outside_guarantee,.moving_violation{{background:#fd8}}img{{max-width:100%}}code{{font-size:85%}}</style></head>
<body><h1>Randomized safety campaign: {report['episodes']} episodes</h1>
<p><code>{_esc(cmd)}</code><br>commit {_esc(machine.get('git_commit'))}
{'(with local modifications: ' + _esc(', '.join(machine['git_modified'])) + ')' if machine.get('git_modified') else ''},
{_esc(machine.get('cpu'))}, {machine.get('cpus')} CPUs; {timing};
{stream.get('episodes_from_earlier_sessions') or 0} episodes from earlier sessions{missing}.</p>
<h2>Verdicts</h2><table><tr><th>mode</th>{head}</tr>{body}</table>
<p>Inside Lemma 1's guarantee: {w['episodes']} episodes, {w['with_violations']} with a violation beyond
1 mm / 1 mrad, {w['with_penetrations']} with a SceneGraph penetration; crashes {report['crashes']}.
Moving spheres (beyond Lemma 1, reported apart): {mv['with_violations']} of {mv['episodes']} episodes violated{moving}.</p>
<h3>Smallest margin by constraint kind (inside the guarantee)</h3><table>{margins}</table>
<h2>Worst margin per constraint kind</h2>{img(hist)}
<h2>Margin against difficulty</h2>{img(diff)}
<h2>The {len(rows)} tightest episodes</h2>
<p>Margins in tolerances (1 mm, 1 mrad); −1 or below is a violation. Each replay reruns the episode with Meshcat.</p>
<table><tr><th>seed</th><th>mode</th><th>verdict</th><th>tightest kind</th><th>margin</th><th>fallback steps</th>
<th>replay</th><th>recording</th></tr>{''.join(rows)}</table>
</body></html>
"""


def write_html_report(report: dict, records: list[dict], path: str | Path, recordings_dir: str | Path | None = None,
                      record: int = 0) -> Path:
    """Write the page to ``path``; with ``record`` > 0, first replay that many of the worst
    episodes into ``recordings_dir`` (default: the page's directory) and link them."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec_dir = Path(recordings_dir) if recordings_dir is not None else path.parent
    recordings = record_worst(records, report["params"], rec_dir, record) if record > 0 else None
    path.write_text(render_html(report, records, recordings, page_dir=path.parent), encoding="utf-8")
    return path


__all__ = ["WORST_LISTED", "record_worst", "render_html", "tightest", "worst_episodes", "write_html_report"]
