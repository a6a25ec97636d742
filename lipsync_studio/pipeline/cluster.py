"""Where the parallel work of batches and cross-validation runs: ``--scheduler`` none | local | URL.

``none`` keeps joblib's own local processes (loky). ``local`` starts a Dask ``LocalCluster`` of
worker processes on loopback for the length of the job. ``tcp://HOST:PORT`` joins a running Dask
scheduler (``dask scheduler``, ``dask worker``, or any deployment: SSH, Kubernetes, SLURM through
dask-jobqueue). Either Dask form runs the same joblib calls through ``joblib.parallel_config(
backend="dask")``, so a job is written once and its results do not depend on where it ran.

The scheduler is checked before any work: an unreachable address, or a cluster with no workers,
is one ``ParameterError`` naming the address and what to do.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from lipsync_studio.config import SCHEDULERS, check_scheduler
from lipsync_studio.errors import ParameterError

logger = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 5.0
"""How long the reachability check waits for the scheduler's port before giving up."""

WORKERS_TIMEOUT_S = 30.0
"""How long to wait for a reachable scheduler to have at least one worker."""


@dataclass(frozen=True)
class Backend:
    """What a job needs to know about where it runs.

    Attributes
    ----------
    scheduler : "none", "local" or the scheduler's address
    n_jobs : the ``n_jobs`` to give ``joblib.Parallel``
    workers : worker processes (for a Dask cluster, those connected when the job started)
    client : the ``distributed.Client``, or None for joblib's local processes
    """

    scheduler: str
    n_jobs: int
    workers: int
    client: Any = None


def check_reachable(address: str, *, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Open and close a TCP connection to the scheduler at ``address``.

    Raises
    ------
    ParameterError
        one line naming the address, the reason and how to start a scheduler.
    """
    parts = urlsplit(check_scheduler(address))
    assert parts.hostname is not None and parts.port is not None
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=timeout):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ParameterError(
            f"cannot reach the Dask scheduler at {address} ({reason}); start one with "
            f"`dask scheduler --port {parts.port}` and workers with `dask worker {address}`, "
            "or use --scheduler local"
        ) from None


@contextmanager
def compute_backend(
    scheduler: str = SCHEDULERS[0], *, jobs: int = 0, scatter: Sequence[Any] = ()
) -> Iterator[Backend]:
    """A context in which ``joblib.Parallel(n_jobs=backend.n_jobs)`` runs on ``scheduler``.

    Parameters
    ----------
    scheduler : "none" (joblib's local processes), "local" (a Dask LocalCluster of processes on
        loopback, closed at the end) or "tcp://HOST:PORT" (a running Dask scheduler)
    jobs : local processes for "none", or worker processes of the LocalCluster; 0 is one per core.
        Unused for an address: the cluster has the workers it has.
    scatter : objects sent to the Dask workers once, before the tasks, instead of with every task
        that takes them as an argument (the same object, by identity)

    Raises
    ------
    ParameterError
        for a malformed or unreachable scheduler, or one without workers, before any work.
    """
    check_scheduler(scheduler)
    cores = os.cpu_count() or 1
    if scheduler == "none":
        n = jobs if jobs > 0 else cores
        yield Backend(scheduler="none", n_jobs=n, workers=n)
        return
    from joblib import parallel_config

    with ExitStack() as stack:
        client = stack.enter_context(_dask_client(scheduler, jobs or cores))
        workers = len(client.scheduler_info(n_workers=-1)["workers"])
        stack.enter_context(parallel_config(backend="dask", client=client, scatter=list(scatter) or None))
        logger.info("running on %s with %d workers", scheduler, workers)
        yield Backend(scheduler=scheduler, n_jobs=-1, workers=workers, client=client)


@contextmanager
def environment_kept() -> Iterator[None]:
    """This process's environment as it was, once the block ends.

    Dask's nannies limit their workers' threads by setting ``OMP_NUM_THREADS``,
    ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` (and ``PYTHONHASHSEED``, ...) in the environment
    of the process that starts the cluster, and leave them there: every process it started
    afterwards would run BLAS on one thread and round differently from this one.
    """
    saved = dict(os.environ)
    try:
        yield
    finally:
        for key in [k for k in os.environ if k not in saved]:
            del os.environ[key]
        for key, value in saved.items():
            if os.environ.get(key) != value:
                os.environ[key] = value


@contextmanager
def _dask_client(scheduler: str, local_workers: int) -> Iterator[Any]:
    """A connected ``distributed.Client``: to a fresh LocalCluster, or to ``scheduler``."""
    from distributed import Client, LocalCluster

    if not logger.isEnabledFor(logging.INFO):
        # Dask sets its own loggers to INFO, which would print a page per run through ours.
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler == "local":
        # One thread a worker: the solver and EM are numpy-bound, and BLAS threads inside each
        # process (limited to one by the nanny) would only fight over the same cores.
        with (
            environment_kept(),
            LocalCluster(
                n_workers=local_workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
        return
    check_reachable(scheduler)
    try:
        client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s")
    except (OSError, TimeoutError) as exc:
        raise ParameterError(
            f"the Dask scheduler at {scheduler} did not answer ({exc}); is it a Dask scheduler?"
        ) from None
    try:
        try:
            client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
        except TimeoutError:
            raise ParameterError(
                f"the Dask scheduler at {scheduler} has no workers after {WORKERS_TIMEOUT_S:g} s; "
                f"start some with `dask worker {scheduler}`"
            ) from None
        yield client
    finally:
        client.close()
