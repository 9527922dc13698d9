"""Where a campaign runs: a loopback-only Dask ``LocalCluster``, a user's scheduler, or this process.

The local cluster binds its scheduler and its workers to 127.0.0.1 and nothing else (this
network is closed and monitored).  Its dashboard is off unless asked for, and then it is on
127.0.0.1 too.  A Dask scheduler and worker always open an HTTP server besides (health,
Prometheus and HTML info pages); without ``--dashboard`` it serves no route at all and listens
on a free loopback port (not 8787, which another user's dashboard may hold).  One worker process per core, one thread each (the runs are pure Python and
numba: threads would only contend for the GIL).
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator

from sbwbus.errors import ConfigError, SbwError

LOOPBACK = "127.0.0.1"
DASHBOARD_ADDRESS = f"{LOOPBACK}:8787"
#: ``--scheduler`` addresses: Dask's TCP or TLS transport, host and port.
SCHEDULER_ADDRESS = re.compile(r"^(tcp|tls)://[^\s/:]+:\d{1,5}$")
CONNECT_TIMEOUT_S = 30
#: Dask settings of the local cluster (its scheduler, nannies and workers), each cutting a periodic
#: cost that an idle 2-worker cluster measured at 58 ms/s of CPU in the driver (scheduler and
#: nannies) and 26 ms/s in each worker, 12 and 5 ms/s with these settings -- CPU taken from
#: the runs when the cluster has as many workers as the machine has cores:
#:
#: * no statistical profiler (it samples the task thread's stack every 10 ms, costly for
#:   pure-Python runs);
#: * the event-loop health check every 1 s instead of every 20 ms in every server (it still
#:   warns of a loop blocked for ``distributed.admin.tick.limit``, 3 s);
#: * the system monitor (CPU, memory, I/O counters for the dashboard) every 2 s instead of 0.5 s;
#: * the nanny's and the worker's memory monitor every 0.5 s instead of 0.1 s (a run holds a few
#:   MB; a worker past its memory limit is still paused or restarted).
#:
#: On a cluster of your own set the same, e.g. ``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s``.
CLUSTER_SETTINGS = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                    "distributed.admin.system-monitor.interval": "2s",
                    "distributed.worker.memory.monitor-interval": "500ms"}


class ClusterError(SbwError):
    """The scheduler given with ``--scheduler`` cannot be reached (CLI exit 3)."""


def check_scheduler_address(address: str) -> str:
    """``address`` if it looks like ``tcp://HOST:PORT`` (or ``tls://``); ConfigError otherwise."""
    if not SCHEDULER_ADDRESS.match(address):
        raise ConfigError(f"--scheduler = {address!r} must be tcp://HOST:PORT or tls://HOST:PORT", "<flag --scheduler>")
    return address


def describe(client) -> str:
    """``N workers (M threads) at ADDRESS`` for the start line; ``this process`` without a client."""
    if client is None:
        return "this process (no Dask)"
    threads = client.nthreads()
    return f"{len(threads)} workers ({sum(threads.values())} threads) at {client.scheduler.address}"


@contextlib.contextmanager
def campaign_client(workers: int, scheduler: str | None = None, dashboard: bool = False) -> Iterator[object]:
    """A ``distributed.Client`` for the campaign (None for ``workers == 0`` without a scheduler).

    Parameters
    ----------
    workers : int
        Worker processes of the local cluster; 0 runs in this process, without Dask.
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:PORT``): connect instead of starting one.
    dashboard : bool
        Serve the local cluster's dashboard on :data:`DASHBOARD_ADDRESS`.

    Raises
    ------
    ClusterError
        The scheduler cannot be reached within :data:`CONNECT_TIMEOUT_S`.
    """
    if scheduler is None and workers == 0:
        yield None
        return
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(check_scheduler_address(scheduler), timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as error:
            raise ClusterError(f"cannot connect to the scheduler at {scheduler}: {error}") from None
        with client:
            yield client
        return
    settings = {**CLUSTER_SETTINGS, **({} if dashboard else {"distributed.scheduler.http.routes": [],
                                                             "distributed.worker.http.routes": []})}
    with dask.config.set(settings):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host=LOOPBACK,
                               dashboard_address=DASHBOARD_ADDRESS if dashboard else None,
                               scheduler_kwargs=None if dashboard else {"dashboard_address": f"{LOOPBACK}:0"})
    with cluster, Client(cluster) as client:
        yield client
