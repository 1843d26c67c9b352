"""Running ensemble batches on Dask (distributed): imported only by `warpflow.ensemble.run_ensemble`
when ``workers`` or ``scheduler`` is given, so Dask stays an optional dependency
(``pip install "warpflow[ensemble]"``).

Each batch is one task. Members write their own files on the worker as they finish (the output
directory must be visible to every worker: always so for a LocalCluster). A task whose worker
dies (killed, out of memory, a crashing driver) is rerun on another worker, up to ``retries``
times (the scheduler's ``distributed.scheduler.allowed-failures``, set for a LocalCluster; a
running scheduler keeps its own setting); ``retries=`` of `Client.submit` covers errors outside
the members. A member that fails is a result, not a task error, so it is not retried.
"""

from __future__ import annotations

import logging
import re
import uuid
from collections.abc import Callable, Sequence

from distributed import Client, LocalCluster, WorkerPlugin, as_completed

from .ensemble import EnsembleError, lost_batch_results


class PinDevice(WorkerPlugin):
    """Pins worker k to ``cuda:gpus[k % len(gpus)]``. k is the trailing number of the worker's
    name: 0..N-1 in a LocalCluster; ``dask worker ADDRESS --nthreads 1 --name gpu0`` for workers
    of one's own. A worker whose name ends in no number uses ``cuda:gpus[0]`` (and says so)."""

    idempotent = False

    def __init__(self, gpus: Sequence[int]):
        self.gpus = [int(g) for g in gpus]

    def setup(self, worker):
        from . import ensemble

        match = re.search(r"(\d+)$", str(worker.name))
        if match is None:
            logging.getLogger("warpflow.ensemble").warning(
                "worker %r has no number at the end of its name: pinned to cuda:%d", worker.name, self.gpus[0])
            k = 0
        else:
            k = int(match.group(1))
        ensemble.WORKER_DEVICE = f"cuda:{self.gpus[k % len(self.gpus)]}"


def _connect(workers: int | None, scheduler: str | None, retries: int):
    import dask

    if workers is not None and scheduler is not None:
        raise EnsembleError("--workers and --scheduler were both given; allowed: one of them (--workers N starts "
                            "a local cluster, --scheduler ADDRESS uses a running one)")
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise EnsembleError(f"cannot connect to the Dask scheduler at {scheduler!r} ({exc}); allowed: the "
                                "address of a running scheduler, e.g. tcp://host:8786") from None
    if workers < 1:
        raise EnsembleError(f"--workers {workers}; allowed: an integer >= 1 (or leave it out to run serially)")
    with dask.config.set({"distributed.scheduler.allowed-failures": int(retries)}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_batches_on_dask(batches: Sequence[Sequence] | Callable[[int], Sequence[Sequence]], task: Callable,
                        record: Callable[[dict], None], *, workers: int | None, scheduler: str | None,
                        gpus: Sequence[int] | None, retries: int, device: str, precision: str | None, runner) -> None:
    """Submit one ``task(batch, device, precision, runner)`` per batch and ``record`` every member
    result as its task finishes; a task that fails as a whole (its workers kept dying) gives
    failed results for its unfinished members. ``batches`` may be a function of the number of
    workers (those connected at the start)."""
    client, cluster = _connect(workers, scheduler, retries)
    try:
        if callable(batches):
            batches = batches(max(1, len(client.scheduler_info().get("workers", {}))))
        if gpus:
            client.register_plugin(PinDevice(gpus), name="warpflow-pin-device")
        token = uuid.uuid4().hex[:8]
        futures = {}
        for batch in batches:
            key = f"warpflow-{batch[0].name}" + (f"-{batch[-1].name}" if len(batch) > 1 else "") + f"-{token}"
            future = client.submit(task, list(batch), device, precision, runner, key=key, pure=False,
                                   retries=retries)
            futures[future] = batch
        for future in as_completed(futures):
            batch = futures[future]
            try:
                results = future.result()
            except Exception as exc:  # KilledWorker after `retries` lost workers, or an error outside run_member
                results = lost_batch_results(batch, f"the Dask task running this member failed: "
                                                    f"{type(exc).__name__}: {exc}")
            for result in results:
                record(result)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
