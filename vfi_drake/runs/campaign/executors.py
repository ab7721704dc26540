"""Where a campaign's episodes run: one interface, several engines.

An :class:`Executor` takes the episode specs and yields each episode's result as soon as it is
done, in whatever order they finish; the runner streams every result to disk as it arrives.

- ``local`` (default): a ``concurrent.futures`` process pool with ``spawn`` workers (each
  imports Drake afresh and builds its own plants and diagrams); one worker runs in-process.
- ``ray``: Ray tasks, one CPU each (extra ``pip install -e .[cluster]``). With ``address`` the
  driver joins that running cluster (``ray start --head`` on one machine, ``ray start
  --address=...`` on the others, vfi-drake installed on every node); without it, it starts a
  local Ray instance with ``workers`` CPUs and shuts it down at the end.

Every engine runs the same function, :func:`episode_task`, in a fresh worker process, so an
episode's trajectory does not depend on the engine (the tests compare trajectory digests). A
worker that dies mid-episode is retried once by Ray (an episode is a pure function of its seed); the local pool reports it as an error, and ``--resume`` picks up from the stream.
"""

from __future__ import annotations

import abc
import concurrent.futures as cf
import logging
import multiprocessing as mp
import time
from collections.abc import Iterable, Iterator

from vfi_drake.runs.campaign.scoring import run_episode

#: The engines ``--executor`` accepts.
EXECUTORS = ("local", "ray")

#: A spec: (index in the campaign, episode seed, mode, duration or None, solver or None).
Spec = tuple[int, int, str, "float | None", "str | None"]
#: What an executor yields per episode: (index, result, wall seconds in the worker).
Outcome = tuple[int, dict, float]

_EXTRA_HINT = "install the cluster extra: pip install -e '.[cluster]'"


def quiet_drake() -> None:
    """Drake's INFO lines (e.g. a Clarabel retry reporting a numerical error before the
    controller falls back) would break the progress line; the report counts those steps."""
    logging.getLogger("drake").setLevel(logging.WARNING)


def episode_task(spec: Spec) -> Outcome:
    """Run one episode in whatever process the engine gives it (never raises: a crash is a result)."""
    quiet_drake()
    index, seed, mode, duration, solver = spec
    start = time.perf_counter()
    result = run_episode(int(seed), mode, duration, solver=solver)
    return int(index), result, time.perf_counter() - start


class Executor(abc.ABC):
    """Runs episode specs and yields :data:`Outcome` s as they finish; :meth:`close` stops
    whatever is still running (also on an exception or Ctrl-C, through ``with``)."""

    name = "base"

    @abc.abstractmethod
    def run(self, specs: list[Spec]) -> Iterator[Outcome]:
        """Submit every spec; yield each outcome as it finishes."""

    def close(self) -> None:
        """Release the engine (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, one episode after the other (``--workers 1``)."""

    name = "serial"

    def run(self, specs: list[Spec]) -> Iterator[Outcome]:
        for spec in specs:
            yield episode_task(spec)


class LocalExecutor(Executor):
    """A ``spawn`` process pool on this machine."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self._pool = cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=quiet_drake)

    def run(self, specs: list[Spec]) -> Iterator[Outcome]:
        futures = [self._pool.submit(episode_task, s) for s in specs]
        for f in cf.as_completed(futures):
            yield f.result()

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class RayExecutor(Executor):
    """Ray tasks on a local instance, or on the cluster at ``address``."""

    name = "ray"

    def __init__(self, workers: int, address: str | None) -> None:
        try:
            import ray
        except ImportError as e:
            raise ImportError(f"executor = 'ray' needs the ray package: {_EXTRA_HINT}") from e
        self._ray = ray
        if address is not None:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
        else:
            # address="local": a new instance of our own, even where `ray start` left a cluster that
            # a bare ray.init() would join. A small object store: results are a few kB each.
            ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False,
                     object_store_memory=100 * 1024 * 1024)
        self._task = ray.remote(num_cpus=1, max_retries=1)(episode_task)
        self._pending: list = []

    def run(self, specs: list[Spec]) -> Iterator[Outcome]:
        ray = self._ray
        self._pending = [self._task.remote(s) for s in specs]
        while self._pending:
            done, self._pending = ray.wait(self._pending, num_returns=1)
            yield ray.get(done[0])

    def close(self) -> None:
        ray = self._ray
        if ray.is_initialized():
            for ref in self._pending:
                ray.cancel(ref, force=True)
            self._pending = []
            ray.shutdown()


def make_executor(name: str, workers: int, address: str | None = None) -> Executor:
    """The executor ``name`` (one of :data:`EXECUTORS`) with ``workers`` workers (for a local
    engine; an existing cluster at ``address`` has its own)."""
    if name not in EXECUTORS:
        raise ValueError(f"executor = {name!r}: must be one of {list(EXECUTORS)}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    if address is not None and name == "local":
        raise ValueError(f"address = {address!r}: only the 'ray' executor joins a cluster (--executor ray)")
    if name == "ray":
        return RayExecutor(workers, address)
    return SerialExecutor() if workers == 1 else LocalExecutor(workers)


def run_all(executor: Executor, specs: Iterable[Spec]) -> Iterator[Outcome]:
    """``executor.run`` on ``specs`` (a no-op for none: engines need not start for nothing)."""
    specs = list(specs)
    if specs:
        yield from executor.run(specs)


__all__ = ["EXECUTORS", "Executor", "LocalExecutor", "Outcome", "RayExecutor", "SerialExecutor",
           "Spec", "episode_task", "make_executor", "quiet_drake", "run_all"]
