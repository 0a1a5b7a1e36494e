"""The one way independent cases (stability cases, validation runs) are run side by side.

:func:`map_cases` maps a module-level function over picklable arguments through

* a Dask cluster given by its scheduler address (``scheduler='tcp://head:8786'``; start one with
  ``dask scheduler`` on the head node and ``dask worker tcp://head:8786 --nthreads 1`` on each
  compute node, or through dask-jobqueue's ``SLURMCluster``): the cases then run on every machine of
  the cluster, and their output folders must lie on a filesystem all of them share;
* else, with ``scheduler=None``, a Dask ``LocalCluster`` when ``dask.distributed`` is installed, or a
  ``concurrent.futures.ProcessPoolExecutor`` when it is not (``scheduler='pool'`` asks for the pool);
* ``workers=1`` without an address runs the cases one after the other in this process, so their
  wall times are measured on an otherwise idle machine.

The command-line spelling is ``--scheduler ADDRESS|pool`` with ``--jobs N`` workers.
"""

from hybridgran.errors import InputError


def map_cases(function, args, workers=2, scheduler=None):
    """``[function(a) for a in args]`` run through the scheduler above; returns (results in the order of
    ``args``, the name of the scheduler used). An address without ``dask.distributed`` installed is an
    InputError that says so."""
    args = list(args)
    workers = max(1, int(workers))
    if workers == 1 and not scheduler:
        return [function(a) for a in args], "in process, one case at a time"
    if scheduler != "pool":
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            if scheduler:
                message = f"scheduler {scheduler!r} needs dask.distributed: pip install 'dask[distributed]'"
                raise InputError(message) from None
        else:
            return _map_dask(Client, LocalCluster, function, args, workers, scheduler)
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(function, args))
    return results, f"concurrent.futures.ProcessPoolExecutor({workers})"


def _map_dask(client_type, cluster_type, function, args, workers, scheduler):
    if scheduler:
        client, cluster = client_type(scheduler), None
    else:
        cluster = cluster_type(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
        )
        client = client_type(cluster)
    try:
        results = client.gather(client.map(function, args, pure=False))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results, "dask.distributed " + (scheduler or f"LocalCluster({workers} workers)")
