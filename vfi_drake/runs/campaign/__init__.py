"""Randomized safety campaign: many short closed-loop runs, each judged by independent referees.

Each *episode* is the cup-on-table scenario (:file:`diagrams/cup_on_table.yaml`, or its torque
variant) with, drawn from the episode's own seed:

- a random start inside the controlled joints' limits, perturbed from the paper's pose; half
  the torque episodes also start moving, with a random joint velocity scaled down, if need be,
  to ``PREMISE_SAFETY`` times the largest one Lemma 1's premise allows
  (:func:`~vfi_drake.runs.campaign.sampling.lemma1_velocity_scale`);
- random VFI obstacles — world planes, spheres and cylinders (constraint kinds ``plane``,
  ``sphere``, ``cylinder``) placed near a robot point (hand, cup base or elbow) at a random gap —
  and, often, the cup cone with a random ``phi_safe``; obstacles are placed *after* the start is
  drawn, on the admissible side of it, so every episode starts outside every unsafe set;
- in a fraction (``MOVING_FRACTION``) of the episodes a *moving* sphere (kind ``moving_sphere``)
  that starts at rest near a robot point and later moves toward it, stopping up to 6 cm past
  the point's safe boundary (the point has to get out of the way);
- a random task: the paper's cup-to-table distance, or a hand/cup position target that is
  reachable, unreachable (far away) or behind a sphere obstacle;
- random but valid gains (η, η₁/η₂ with η₁² > 4η₂, kp/kd with kd² > 4kp, eq. 3's k); with a
  moving sphere, η₁/η₂ whose slow root is at least ``MOVING_SLOW_ROOT`` (:func:`~vfi_drake.runs.campaign.sampling.sample_gains`).

Every episode keeps a fixed *safety envelope* too: joint limits (Sec. V), the torso–forearm
constraint (eq. 13), a "table guard" plane keeping the hand, elbow and cup above the table top,
and a ``scene_collision`` constraint (SceneGraph signed distances of every non-filtered
collision-geometry pair, robot–robot and robot–table, within ``SCENE_INFLUENCE_M``, kept at
``SCENE_D_SAFE_M``). Pairs no controlled joint moves relative to each other (the held right arm
vs the chest or head) have a constant distance and are left out of the controller's rows.

The project's one referee (:mod:`vfi_drake.runs.referee`) scores every episode, independently
of what the controller computed: SceneGraph penetration (the station's ``collisions`` port) at
every control step, and each constraint's margin recomputed from the logged joint positions
and time with its own geometry. A violation is a margin below −1 mm (−1e-3 rad for angles).

Episodes whose initial state breaks Lemma 1's premise (``η₁ D̃₀ ≥ 2|Ḋ₀|`` false for some row,
or ``D̃₀ ≤ 0``) are *outside the guarantee*: they are run and reported with their outcome, but
counted separately from the violations of the episodes the theory covers.

Starts that collide (SceneGraph) or violate the envelope are rejected and redrawn. The velocity
episodes run at the scenario's 50 Hz; torque episodes use a 2 ms step (500 Hz, not the paper's
1 kHz) to keep the campaign to minutes — the controller and plant both run at that rate.

Episodes run on an executor (:mod:`~vfi_drake.runs.campaign.executors`: a local ``spawn``
process pool, or Ray on a local instance or an existing cluster); every worker builds its own
Drake objects. Each finished episode is appended to ``episodes.jsonl`` at once
(:mod:`~vfi_drake.runs.campaign.stream`), ``--resume`` skips the seeds the stream holds, and the
report is computed from the stream. Every episode's seed is derived from the master seed and its
index, so ``--replay SEED`` reruns it exactly (with Meshcat, writing an HTML recording) and
checks its trajectory digest against the streamed one.

The package, one module per job: :mod:`~vfi_drake.runs.campaign.params` (the fixed parameters),
:mod:`~vfi_drake.runs.campaign.world` (the per-process Drake objects),
:mod:`~vfi_drake.runs.campaign.sampling` (seeds, modes and the random episode),
:mod:`~vfi_drake.runs.campaign.scoring` (running and scoring one episode),
:mod:`~vfi_drake.runs.campaign.report` (the JSON report and its summary),
:mod:`~vfi_drake.runs.campaign.stream` (the JSON-lines stream of episodes),
:mod:`~vfi_drake.runs.campaign.executors` (where episodes run),
:mod:`~vfi_drake.runs.campaign.html_report` (the HTML page with its plots) and
:mod:`~vfi_drake.runs.campaign.runner` (``run_campaign``, ``main`` and ``--replay``).
"""

from __future__ import annotations

from vfi_drake.runs.campaign.executors import EXECUTORS, make_executor
from vfi_drake.runs.campaign.html_report import write_html_report
from vfi_drake.runs.campaign.report import build_report, summary_lines
from vfi_drake.runs.campaign.runner import main, run_campaign
from vfi_drake.runs.campaign.stream import read_stream
from vfi_drake.runs.campaign.sampling import episode_mode, episode_seed, lemma1_velocity_scale, make_episode
from vfi_drake.runs.campaign.scoring import run_episode
from vfi_drake.runs.campaign.world import World, get_world

__all__ = ["EXECUTORS", "World", "build_report", "make_executor", "read_stream", "write_html_report", "episode_mode", "episode_seed", "get_world", "lemma1_velocity_scale",
           "main", "make_episode", "run_campaign", "run_episode", "summary_lines"]
