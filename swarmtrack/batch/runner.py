"""Many flights at once: one Dask task per flight on local worker processes (default), on a
``dask.distributed`` cluster, or in this process one after another (``serial``).

Each task runs :func:`swarmtrack.batch.flight_run.process_flight` on its worker, which writes the
flight's partition into the archive itself (so the archive must be one every worker can write:
a local folder for local workers, a shared file system or an object-store URL for a cluster);
the client only gathers the summary rows. A worker that dies takes its flight with it: Dask hands the task to
another worker (up to ``distributed.scheduler.allowed-failures`` times), after which the flight
is recorded as failed; the flights finished before are already in the archive.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from geometry.errors import InputError
from swarmtrack.archive.extra import require
from swarmtrack.archive.store import open_store
from swarmtrack.batch.flight_run import FlightOutcome, one_line_error, process_flight, record_failure
from swarmtrack.batch.flights import FlightSpec
from swarmtrack.batch.job import BatchJob

SERIAL = "serial"
LOCAL = "local"
#: Dask settings of the local workers, by environment for measuring (``SWARMTRACK_BATCH_PROFILE=1``
#: keeps Dask's statistical profiler): the profiler samples every worker's stack 100 times a
#: second, for a dashboard the local cluster does not serve.
WORKER_CONFIG = {"distributed.worker.profile.enabled": os.environ.get("SWARMTRACK_BATCH_PROFILE") == "1"}


def run_batch(
    specs: Sequence[FlightSpec],
    job: BatchJob,
    root: str | Path,  # a folder or an fsspec URL
    *,
    scheduler: str = LOCAL,
    workers: int = 2,
    connect_timeout_s: float = 10.0,
    progress: bool = False,
    client: Any = None,
    on_outcome: Callable[[FlightOutcome], None] | None = None,
) -> list[FlightOutcome]:
    """Run every flight of ``specs`` into the archive at ``root``; outcomes in the order of ``specs``.

    Parameters
    ----------
    scheduler : ``serial`` (this process), ``local`` (a ``LocalCluster`` of ``workers``
        single-threaded processes, started and stopped here) or a scheduler address
        (``tcp://host:8786``), tried for ``connect_timeout_s`` seconds.
    client : an existing ``distributed.Client`` to use instead (tests, notebooks).
    progress : one bar over flights on stderr.
    on_outcome : called with each outcome as it arrives (in completion order).
    """
    store = open_store(root, create=True)
    store.clear_staging()
    folder = store.root
    bar = _progress_bar(len(specs), progress)
    outcomes: dict[str, FlightOutcome] = {}

    def arrived(outcome: FlightOutcome) -> None:
        outcomes[outcome.flight] = outcome
        bar.update(1)
        bar.set_postfix_str(_counts(outcomes.values()), refresh=False)
        if on_outcome is not None:
            on_outcome(outcome)

    try:
        if scheduler == SERIAL and client is None:
            for spec in specs:
                arrived(process_flight(spec, job, folder))
        else:
            with _client(client, scheduler, workers, connect_timeout_s) as dask_client:
                _run_on(dask_client, specs, job, folder, arrived)
    finally:
        bar.close()
    return [outcomes[spec.flight] for spec in specs]


def _run_on(client: Any, specs: Sequence[FlightSpec], job: BatchJob, folder: str, arrived: Callable) -> None:
    distributed = require("distributed")
    run = uuid.uuid4().hex[:8]
    futures = {
        client.submit(process_flight, spec, job, folder, key=f"flight-{spec.flight}-{run}", pure=False): spec
        for spec in specs
    }
    try:
        for future in distributed.as_completed(futures):
            spec = futures[future]
            try:
                arrived(future.result())
            except Exception as err:
                message = f"worker lost while running this flight ({one_line_error(err)})"
                arrived(FlightOutcome(spec.flight, "failed", message, _failed_row(folder, spec, job, message)))
    except BaseException:
        client.cancel(list(futures))
        raise


def _failed_row(folder: str, spec: FlightSpec, job: BatchJob, message: str) -> dict[str, Any]:
    row = {"status": "failed", "error": message, "version": job.version, "worker": "client"}
    return record_failure(folder, spec.flight, row)


@contextlib.contextmanager
def _client(client: Any, scheduler: str, workers: int, connect_timeout_s: float) -> Iterator[Any]:
    if client is not None:
        yield client
        return
    distributed = require("distributed")
    dask = require("dask")
    if scheduler == LOCAL:
        if workers < 1:
            raise InputError(f"--workers must be >= 1, got {workers}")
        with dask.config.set(WORKER_CONFIG):
            cluster = distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,  # the tracker is single-threaded Python: one flight per process
                processes=True,
                dashboard_address=None,
                silence_logs=logging.CRITICAL,  # a lost worker is reported per flight, not as a log traceback
            )
            with cluster, distributed.Client(cluster) as local:
                yield local
        return
    with connect(scheduler, connect_timeout_s) as remote:
        yield remote


@contextlib.contextmanager
def connect(address: str, timeout_s: float) -> Iterator[Any]:
    """A client of the scheduler at ``address``; a scheduler that does not answer within
    ``timeout_s`` is one ``InputError`` line."""
    distributed = require("distributed")
    try:
        client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(
            f"--scheduler {address}: no Dask scheduler answered within {timeout_s:g} s ({one_line_error(err)})"
        ) from None
    with client:
        yield client


def _counts(outcomes: Any) -> str:
    counts = {"ok": 0, "skipped": 0, "failed": 0}
    for outcome in outcomes:
        counts[outcome.status] += 1
    return " ".join(f"{k} {v}" for k, v in counts.items())


def _progress_bar(total: int, enabled: bool) -> Any:
    tqdm = require("tqdm").tqdm
    return tqdm(total=total, unit="flight", desc="batch", disable=not enabled, file=sys.stderr, dynamic_ncols=True)


def default_workers() -> int:
    """One worker per CPU this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
