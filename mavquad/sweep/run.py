"""Fly a sweep on Dask: chunk the batch into tasks of about a second, stream finished chunks to a journal.

The client packs every flight (``batch.pack``, which also checks each one), splits the batch into
chunks whose estimated compute is about ``TASK_S`` (steps × a per-step cost of the model), and
submits each chunk (``Batch.select``) as one task: a worker calls ``batch.run(chunk,
parallel=False)`` (one core per worker process). As tasks finish (``as_completed``) their summary
rows are appended to ``journal.csv`` in the output folder and flushed, so an interrupted sweep
keeps every finished chunk; ``--resume`` reads the journal and submits only the missing rows.

The default cluster is an embedded ``dask.distributed.LocalCluster``: one single-threaded worker
process per core, on 127.0.0.1, no dashboard, started and closed here; ``scheduler`` (a
``tcp://HOST:PORT`` address) uses an existing cluster instead.
"""

from __future__ import annotations

import contextlib
import csv
import os
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from mavquad.batch import SUMMARY_DTYPE, Batch, run
from mavquad.models import kernels as mk

__all__ = ["TASK_S", "Journal", "chunks", "cluster", "fly_chunk", "fly_sweep"]

TASK_S = 1.0  # target compute per task
# compiled-loop cost of one physics step with the controller, on this kind of machine (docs/batch.md)
STEP_COST_S = {mk.MODEL_SIMPLE: 0.8e-6, mk.MODEL_FULL: 1.7e-6}
JOURNAL_FIELDS = ("row", *SUMMARY_DTYPE.names)  # type: ignore[misc]


def chunks(batch: Batch, rows: np.ndarray, task_s: float = TASK_S) -> list[np.ndarray]:
    """``rows`` of ``batch`` split into consecutive runs of about ``task_s`` estimated compute each."""
    if not len(rows):
        return []
    cost = batch.steps()[rows] * np.where(batch.kind[rows] == mk.MODEL_FULL, STEP_COST_S[mk.MODEL_FULL],
                                          STEP_COST_S[mk.MODEL_SIMPLE])
    task = np.floor(np.cumsum(cost) / task_s).astype(np.int64)  # task number of each row
    return [rows[task == t] for t in np.unique(task)]


def fly_chunk(chunk: Batch) -> np.ndarray:
    """A task: fly one chunk on the worker's single thread; its summary table (``SUMMARY_DTYPE``)."""
    return run(chunk, parallel=False).summary


class Journal:
    """Finished flights, one CSV line each (row index, summary fields), appended and flushed per chunk.

    Floats are written with ``repr`` so they read back bit for bit; a torn last line (an interrupt
    in mid-write) is ignored when read.
    """

    def __init__(self, path: Path) -> None:
        self.path = path

    def read(self) -> dict[int, np.void]:
        """Row index -> summary row, for every complete line."""
        done: dict[int, np.void] = {}
        if not self.path.exists():
            return done
        with self.path.open(newline="") as fh:
            lines = fh.read().splitlines(keepends=True)
        for line in lines[1:]:
            fields = line.rstrip("\r\n").split(",")
            if not line.endswith("\n") or len(fields) != len(JOURNAL_FIELDS):
                continue
            row = np.zeros((), dtype=SUMMARY_DTYPE)
            for name, text in zip(JOURNAL_FIELDS[1:], fields[1:], strict=True):
                row[name] = float(text)
            done[int(fields[0])] = row[()]  # type: ignore[assignment]
        return done

    def start(self, keep: bool) -> None:
        """Ready to append; ``keep`` False starts an empty journal, True cuts a torn last line off."""
        if not keep or not self.path.exists():
            with self.path.open("w", newline="") as fh:
                csv.writer(fh, lineterminator="\n").writerow(JOURNAL_FIELDS)
            return
        text = self.path.read_bytes()
        with self.path.open("r+b") as fh:
            fh.truncate(text.rfind(b"\n") + 1)

    def append(self, rows: np.ndarray, summary: np.ndarray) -> None:
        with self.path.open("a", newline="") as fh:
            for i, s in zip(rows, summary, strict=True):
                fh.write(",".join([str(int(i)), *(repr(s[name].item()) for name in JOURNAL_FIELDS[1:])]) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


@contextlib.contextmanager
def cluster(scheduler: str | None, timeout_s: float = 60.0) -> Iterator[object]:
    """A ``distributed.Client``: on the cluster at ``scheduler``, or on an embedded LocalCluster closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler, timeout=timeout_s) as client:
            yield client
        return
    with LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=40) as local, Client(local, timeout=timeout_s) as client:
        yield client


def fly_sweep(batch: Batch, journal: Journal, done: Mapping[int, object], *, scheduler: str | None = None,
              task_s: float = TASK_S, progress: bool = True) -> int:
    """Fly every row of ``batch`` not in ``done`` on Dask, appending finished chunks to ``journal``.

    Returns the number of flights flown here.
    """
    from distributed import as_completed
    from tqdm import tqdm

    todo = np.setdiff1d(np.arange(len(batch)), np.fromiter(done, dtype=np.int64, count=len(done)))
    parts = chunks(batch, todo, task_s)
    flown = 0
    with tqdm(total=len(batch), initial=len(batch) - len(todo), unit="flight", disable=not progress,
              desc="sweep") as bar:
        if not parts:
            return 0
        with cluster(scheduler) as client:
            futures = {client.submit(fly_chunk, batch.select(rows), pure=False): rows  # type: ignore[attr-defined]
                       for rows in parts}
            for future in as_completed(futures):
                rows = futures.pop(future)
                journal.append(rows, future.result())
                flown += len(rows)
                bar.update(len(rows))
    return flown
