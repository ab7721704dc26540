"""The campaign's episode stream: one JSON line per finished episode, appended and flushed as each
episode comes back from the executor, so a killed campaign loses only the episodes in flight.

A line is the episode's result (:func:`vfi_drake.runs.campaign.scoring.run_episode`: seed, mode,
worst margin per constraint and per kind, fallback counts, the trajectory's digest, the
difficulty of the episode) plus ``campaign`` (the arguments that define which episodes these
are: master seed, mode, duration, solver), ``index`` (the episode's index in the campaign),
``verdict`` (:func:`verdict_of`) and ``wall_s`` (the episode's wall time in its worker, build
and scoring included). ``--resume`` reads the stream back and skips the seeds it already holds;
the final report is computed from the stream, never from what is held in memory.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

#: The stream's file name inside the campaign's output directory.
STREAM_NAME = "episodes.jsonl"

#: Every verdict an episode can get, from the worst down.
VERDICTS = ("crash", "fail", "outside_guarantee", "moving_violation", "pass")


def verdict_of(result: dict) -> str:
    """One word per episode: ``crash``; ``fail`` (inside Lemma 1's guarantee, a constraint it
    covers violated beyond tolerance or a SceneGraph penetration); ``outside_guarantee`` (the
    start breaks Lemma 1's premise: reported apart whatever happened); ``moving_violation`` (only
    a moving obstacle's margin, beyond Lemma 1, went below tolerance); ``pass``."""
    if "crash" in result:
        return "crash"
    if not result["within_guarantee"]:
        return "outside_guarantee"
    if result["violations"] or result["penetrations"]:
        return "fail"
    if result.get("moving_obstacle_violations"):
        return "moving_violation"
    return "pass"


def stream_record(result: dict, campaign: dict, index: int, wall_s: float) -> dict:
    """The stream line of one episode (see the module docstring)."""
    return {"campaign": dict(campaign), "index": int(index), "verdict": verdict_of(result), "wall_s": float(wall_s),
            **result}


def read_stream(path: str | Path) -> list[dict]:
    """Every complete line of the stream at ``path`` ([] if there is none). A last line without
    its newline is an episode whose write a kill interrupted: it is left out (and rerun on
    ``--resume``). A malformed complete line is an error naming the file and the line."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    complete = lines[:-1]  # the part after the last newline is empty or an interrupted write
    out = []
    for number, line in enumerate(complete, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: line {number} is not JSON ({e.msg}): {line[:80]!r}") from e
    return out


class EpisodeStream:
    """The stream of one campaign at ``path``, opened fresh (truncated) or, with ``resume``, read
    back: :attr:`done` holds the records already there whose ``campaign`` matches, by seed."""

    def __init__(self, path: str | Path, campaign: dict, resume: bool) -> None:
        self.path = Path(path)
        self.campaign = dict(campaign)
        self.done: dict[int, dict] = {}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume and self.path.exists():
            for record in read_stream(self.path):
                other = record.get("campaign")
                if other != self.campaign:
                    diff = {k: (other or {}).get(k) for k in self.campaign if (other or {}).get(k) != self.campaign[k]}
                    raise ValueError(f"--resume: {self.path} is the stream of another campaign "
                                     f"({', '.join(f'{k} = {v!r}' for k, v in diff.items())}; this one has "
                                     f"{', '.join(f'{k} = {self.campaign[k]!r}' for k in diff)}); "
                                     "use another --out or the same arguments")
                self.done.setdefault(int(record["seed"]), record)
            self._drop_interrupted_line()
        else:
            self.path.write_text("", encoding="utf-8")
        self._file = self.path.open("a", encoding="utf-8")

    def _drop_interrupted_line(self) -> None:
        """Cut a last line a kill left unfinished, so the next record starts on a line of its own."""
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end != len(data):
            with self.path.open("r+b") as f:
                f.truncate(end)

    def append(self, record: dict) -> None:
        """Write one record as a line and push it to the disk before the next episode is taken."""
        self._file.write(json.dumps(record, ensure_ascii=False, allow_nan=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.done.setdefault(int(record["seed"]), record)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> EpisodeStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["STREAM_NAME", "VERDICTS", "EpisodeStream", "read_stream", "stream_record", "verdict_of"]
