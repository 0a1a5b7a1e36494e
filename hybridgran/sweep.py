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

The command-line spelling is ``--scheduler ADDRESS|pool`` with ``--jobs N`` workers. ``on_result``
hears of each case as it finishes (in the order they finish), so a long sweep can write what it has.
"""

from hybridgran.errors import InputError


def map_cases(function, args, workers=2, scheduler=None, on_result=None):
    """``[function(a) for a in args]`` run through the scheduler above; returns (results in the order of
    ``args``, the name of the scheduler used). ``on_result(i, result)`` is called in this process as
    case i finishes. An address without ``dask.distributed`` installed is an InputError that says so."""
    args = list(args)
    workers = max(1, int(workers))
    heard = on_result or (lambda i, result: None)
    if workers == 1 and not scheduler:
        results = []
        for i, a in enumerate(args):
            results.append(function(a))
            heard(i, results[-1])
        return results, "in process, one case at a time"
    if scheduler != "pool":
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ImportError:
            if scheduler:
                message = f"scheduler {scheduler!r} needs dask.distributed: pip install 'dask[distributed]'"
                raise InputError(message) from None
        else:
            return _map_dask(Client, LocalCluster, as_completed, function, args, workers, scheduler, heard)
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(function, a): i for i, a in enumerate(args)}
        results = _gather(as_completed(futures), futures, len(args), heard)
    return results, f"concurrent.futures.ProcessPoolExecutor({workers})"


def _gather(finished, index, n, heard):
    """Results by case index from futures as they finish (``index``: future -> case index)."""
    results = [None] * n
    for future in finished:
        i = index[future]
        results[i] = future.result()
        heard(i, results[i])
    return results


def _map_dask(client_type, cluster_type, as_completed, function, args, workers, scheduler, heard):
    if scheduler:
        client, cluster = client_type(scheduler), None
    else:
        cluster = cluster_type(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
        )
        client = client_type(cluster)
    try:
        futures = client.map(function, args, pure=False)
        results = _gather(as_completed(futures), {f: i for i, f in enumerate(futures)}, len(args), heard)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results, "dask.distributed " + (scheduler or f"LocalCluster({workers} workers)")
