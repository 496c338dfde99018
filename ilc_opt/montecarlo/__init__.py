"""Monte-Carlo sweeps: seeded draws run through any :class:`concurrent.futures.Executor`.

:func:`map_seeded` calls ``fn(index, seed_sequence, *args)`` for ``index = 0 ... n-1``,
each draw with its own :class:`numpy.random.SeedSequence` (:func:`task_seed`:
``SeedSequence(base_seed, spawn_key=(index,))``, what ``SeedSequence(base_seed).spawn(n)
[index]`` gives), and returns the results in index order as :class:`Draws`. A draw's
random numbers depend only on the base seed and its index: the results are the same
whichever executor ran the draws, on how many workers, and in whatever order they
finished (bit for bit where the draws compute alike: see :func:`map_seeded` on
multithreaded BLAS). A draw that runs :func:`~ilc_opt.run_trials` and returns its
:class:`~ilc_opt.History` gives :class:`Draws` whose ``error_norms`` are shaped
``(draws, trials)``, with their mean and quantiles over the draws.

Executors
---------
- ``executor=None``: a :class:`~concurrent.futures.ProcessPoolExecutor` with as many
  workers as the process has cores (:func:`available_cores`, at most one per draw),
  created and shut down by the call.
- Any executor passed in (a thread pool, a process pool, a serial executor in a test)
  is used as is and left running.
- A Dask cluster: ``distributed.Client.get_executor()`` returns a
  ``concurrent.futures``-compatible executor whose draws run on the cluster::

      from distributed import Client, LocalCluster

      with LocalCluster(n_workers=4) as cluster, Client(cluster) as client:
          draws = map_seeded(one_draw, 200, executor=client.get_executor())

  ``ilc-opt`` must be installed on the workers, and ``fn`` importable there as for a
  process pool (Dask also ships a function defined in a notebook). Dask is not a
  dependency of ``ilc-opt`` (its ``dask`` extra installs ``distributed``).

Progress is a bar of the draws finished (:func:`ilc_opt.progress.progress_bar`).
"""

from ilc_opt.montecarlo.draws import Draws
from ilc_opt.montecarlo.seeds import task_seed
from ilc_opt.montecarlo.sweep import available_cores, map_seeded

__all__ = ["Draws", "available_cores", "map_seeded", "task_seed"]
