"""The pipeline's tasks on Dask distributed: a LocalCluster of worker processes, or a TLS scheduler.

``studio run SESSION --workers N`` starts a :class:`distributed.LocalCluster` of ``N`` worker
processes with one thread each, bound to 127.0.0.1 and speaking TLS with throwaway certificates
(:meth:`distributed.security.Security.temporary`), so another user of the machine cannot submit
to it either; ``--scheduler tls://HOST:8786`` connects to a farm's scheduler with the user's
certificates (``--tls-ca/--tls-cert/--tls-key``, or the ``distributed.comm.tls`` section of the
Dask configuration). Plain ``tcp://`` is refused: it is unauthenticated, and the scheduler and
workers unpickle what they are sent — anyone who can reach the port runs code as the farm user.

A task travels as ``run_task(fn, session_root, args)``: a function name, a path on shared storage
and a few JSON-able arguments (:mod:`studio.app.executor`); the worker imports the studio, decodes
the frames it needs from the session's videos and writes its outputs there. Nothing recorded in the
session (ledger, manifest artifacts) is written by this module: the pipeline records each task
on the client when it has finished (single writer).

Each worker process is one core: ``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS`` and OpenCV's thread
count are 1 in it, so N workers use N cores and no more (a farm's workers are started the same
way: ``dask worker --nthreads 1 --nworkers K`` with those variables set). Numba kernels come from
their on-disk cache (``cache=True``): a worker compiles nothing that the bootstrap compiled.
"""

from __future__ import annotations

import os
from typing import Iterator

from studio.app.executor import Task, run_task, task_error
from studio.engine.progress import Progress, as_progress

__all__ = ["DaskExecutor", "FarmError", "WORKER_ENV", "tls_security", "check_scheduler_address"]

#: environment of a worker process: one core each (the farm's unit of parallelism is the task)
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1"}


class FarmError(RuntimeError):
    """The cluster cannot be used as asked (an insecure address, missing certificates, no scheduler)."""


def check_scheduler_address(address: str) -> str:
    """``address`` if it is a ``tls://`` one; FarmError saying why and what to do otherwise."""
    scheme = address.split("://", 1)[0] if "://" in address else "tcp"
    if scheme != "tls":
        raise FarmError(f"scheduler {address!r}: plain {scheme}:// is unauthenticated and the scheduler unpickles "
                        "what it is sent (anyone who reaches the port runs code as you); start the scheduler with "
                        "TLS certificates and give tls://HOST:8786 with --tls-ca, --tls-cert and --tls-key "
                        "(README: Farm)")
    return address


def tls_security(ca: str | None = None, cert: str | None = None, key: str | None = None):
    """A :class:`distributed.Security` for a TLS farm with encryption required: the given files, or
    the Dask configuration's ``distributed.comm.tls`` section when none is given."""
    from distributed.security import Security

    given = [x for x in (ca, cert, key) if x]
    if given and len(given) < 3:
        raise FarmError("--tls-ca, --tls-cert and --tls-key go together (the farm's CA, your certificate and its key)")
    for path in given:
        if not os.path.isfile(path):
            raise FarmError(f"TLS file {path!r} does not exist")
    if given:
        return Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, require_encryption=True)
    sec = Security(require_encryption=True)   # reads distributed.comm.tls.* from the Dask config
    if not (sec.tls_ca_file and sec.tls_client_cert):
        raise FarmError("a tls:// scheduler needs certificates: give --tls-ca, --tls-cert and --tls-key, or set "
                        "distributed.comm.tls.ca-file and distributed.comm.tls.client.cert/key in the Dask config")
    return sec


def _numba_cache_misses() -> int:
    """Compilations in this process so far (a miss of a ``cache=True`` kernel's on-disk cache)."""
    import sys

    numba = sys.modules.get("numba")
    if numba is None:
        return 0
    from numba.core.registry import CPUDispatcher

    total = 0
    for mod in list(sys.modules.values()):
        for obj in list(getattr(mod, "__dict__", {}).values()) if getattr(mod, "__name__", "").startswith("studio") else ():
            if isinstance(obj, CPUDispatcher):
                total += sum(obj.stats.cache_misses.values())
    return total


def run_task_on_worker(fn: str, session_root: str, args: dict) -> dict:
    """What a worker runs: :func:`run_task`, with the OpenCV threads held to one and a
    ``_worker`` entry (its address and how many kernels it compiled during the task)."""
    import cv2

    cv2.setNumThreads(1)
    before = _numba_cache_misses()
    out = run_task(fn, session_root, args)
    try:
        from distributed import get_worker

        who = get_worker().address
    except (ImportError, ValueError):
        who = "?"
    out["_worker"] = {"address": who, "pid": os.getpid(), "compiled": _numba_cache_misses() - before}
    return out


class DaskExecutor:
    """Tasks on a Dask cluster (module docstring). Make one with :meth:`local` or :meth:`remote`;
    :meth:`close` shuts down a cluster it started (a remote one is left running)."""

    name = "dask"

    def __init__(self, client, cluster=None):
        self.client = client
        self.cluster = cluster

    @classmethod
    def local(cls, workers: int, *, secure: bool = True) -> "DaskExecutor":
        """A LocalCluster of ``workers`` processes × 1 thread on 127.0.0.1 (TLS unless ``secure`` is false)."""
        from distributed import Client, LocalCluster

        if workers < 1:
            raise FarmError(f"--workers must be at least 1 (got {workers})")
        kw = {}
        if secure:
            from distributed.security import Security

            kw = {"security": Security.temporary(), "protocol": "tls"}
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, env=dict(WORKER_ENV), **kw)
        return cls(Client(cluster, security=kw.get("security")), cluster)

    @classmethod
    def remote(cls, address: str, security=None, timeout: float = 30.0) -> "DaskExecutor":
        """A client of the farm's scheduler at ``address`` (``tls://`` only: :func:`check_scheduler_address`)."""
        from distributed import Client

        check_scheduler_address(address)
        security = security or tls_security()
        try:
            client = Client(address, security=security, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise FarmError(f"cannot reach the scheduler at {address}: {exc}") from None
        return cls(client)

    def describe(self) -> str:
        workers = self.client.scheduler_info().get("workers", {})
        where = "a LocalCluster" if self.cluster is not None else "the scheduler"
        return f"{where} at {self.client.scheduler.address} ({len(workers)} workers)"

    def map(self, ctx: Progress, session_root: str, tasks: list[Task]) -> Iterator[tuple[Task, dict, str | None]]:
        """Submit every task, yield each as it finishes; on cancel the rest are cancelled."""
        from distributed import wait

        from studio.engine.jobs import Cancelled

        ctx = as_progress(ctx)
        if not tasks:
            return
        futures = {self.client.submit(run_task_on_worker, t.fn, str(session_root), t.args, pure=False,
                                      key=f"{t.label}-{os.urandom(4).hex()}"): t for t in tasks}
        pending = set(futures)
        total = sum(t.cost for t in tasks) or 1.0
        done = 0.0
        try:
            while pending:
                ctx.check_cancel()
                try:
                    finished, pending = wait(pending, timeout=0.25, return_when="FIRST_COMPLETED")
                except TimeoutError:   # nothing finished yet: look at cancel again
                    continue
                for fut in finished:
                    task = futures[fut]
                    done += task.cost
                    if fut.status == "finished":
                        result, error = fut.result(), None
                    else:
                        exc = fut.exception()
                        result, error = {}, task_error(exc) if exc is not None else f"task {fut.status}"
                    ctx.progress(done / total, f"{task.label} ({'failed' if error else 'done'})")
                    yield task, result, error
        except (Cancelled, GeneratorExit, KeyboardInterrupt):
            self.client.cancel(list(pending))
            raise

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def make_executor(workers: int | None = None, scheduler: str | None = None, *, tls_ca: str | None = None,
                  tls_cert: str | None = None, tls_key: str | None = None):
    """The executor ``studio run`` (and the GUI) asked for: a :class:`DaskExecutor` on a new
    LocalCluster of ``workers`` processes, or on the TLS ``scheduler``; else the
    :class:`~studio.app.executor.LocalExecutor`. FarmError names what is wrong."""
    from studio.app.executor import LocalExecutor

    if workers is not None and scheduler is not None:
        raise FarmError("give --workers (a cluster on this machine) or --scheduler (a farm), not both")
    if scheduler is not None:
        check_scheduler_address(scheduler)
        return DaskExecutor.remote(scheduler, tls_security(tls_ca, tls_cert, tls_key))
    if any((tls_ca, tls_cert, tls_key)):
        raise FarmError("--tls-ca/--tls-cert/--tls-key are for --scheduler tls://HOST:PORT")
    if workers is not None:
        return DaskExecutor.local(workers)
    return LocalExecutor()
