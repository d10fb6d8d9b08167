"""Co-tuning's chain runs on Dask distributed: the evaluations of particles x bags.

:class:`DaskEvaluator` is an evaluator of :class:`washout_ros.core.tuning.TuningFitness`: it
sends the bags' motion to every worker once (``Client.scatter(..., broadcast=True)``) and
then one task per candidate and bag, :func:`washout_ros.core.tuning.evaluate_candidate`, the
same function the in-process evaluator runs, gathered in the order submitted. Where the
compiled kernel evaluates the candidates (the classical filter: the washout position and its
per-axis parameters, :meth:`~washout_ros.core.tuning.TuningFitness.evaluate`), it sends the
fitness (with its bags) once and then one task per bag for the whole batch,
:func:`washout_ros.core.tuning.swarm_metrics`: a worker then runs every candidate of the
batch on its bag, in lockstep over its cores. The optimiser
stays in the calling process and sees the same values whatever runs them, so the same seed
gives the same result with 1, 2 or 20 workers (a test checks 2 against in-process, exactly).

:func:`open_evaluator` picks the evaluator:

- ``workers`` 1 and no ``scheduler``: in this process (:class:`~washout_ros.core.tuning
  .InProcess`); Dask is not imported.
- ``workers`` N > 1: an embedded ``LocalCluster`` of N single-threaded worker processes on
  this machine, closed afterwards.
- ``scheduler`` ``tcp://host:8786``: a running cluster (``dask scheduler`` on one machine,
  ``dask worker tcp://host:8786`` on each; every worker needs this package installed, the
  same version). Only the chain runs there; the bags are read, and the result written and
  pushed, where the optimizer runs.

Dask (``dask`` and ``distributed``) is needed only for the last two; rosdistro has no key for
either, so a ROS user installs them with pip (README).
"""

from contextlib import contextmanager

from washout_ros.core.errors import ConfigError
from washout_ros.core.tuning import evaluate_candidate, InProcess, swarm_metrics

__all__ = ['DaskEvaluator', 'open_evaluator']


class DaskEvaluator:
    """Evaluate candidates on the workers of a ``distributed.Client``."""

    def __init__(self, client):
        self.client = client
        self._sent = None        # (the trajectories list it was scattered from, futures)
        self._fitness = None     # (the fitness it was scattered from, its future)

    @property
    def workers(self):
        return len(self.client.scheduler_info().get('workers', {}))

    def __call__(self, candidates, trajectories, names):
        if self._sent is None or self._sent[0] is not trajectories:
            self._sent = (trajectories, self.client.scatter(list(trajectories), broadcast=True))
        futures = [[self.client.submit(evaluate_candidate, params, r, tr, names, pure=False)
                    for tr in self._sent[1]] for params, r in candidates]
        return self.client.gather(futures)

    def swarm(self, fitness, positions, table):
        if self._fitness is None or self._fitness[0] is not fitness:
            self._fitness = (fitness, self.client.scatter(fitness, broadcast=True))
        futures = [self.client.submit(swarm_metrics, self._fitness[1], j, positions, table,
                                      pure=False)
                   for j in range(len(fitness.trajectories))]
        return self.client.gather(futures)


def _dask():
    try:
        import distributed
    except ImportError:
        raise ConfigError('workers > 1 and scheduler need Dask: pip install "dask[distributed]" '
                          '(or run with --workers 1)') from None
    return distributed


@contextmanager
def open_evaluator(workers=1, scheduler=''):
    """The evaluator for ``workers`` and ``scheduler`` (module docstring), closed on exit."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f'workers must be an integer >= 1, got {workers!r}')
    if not scheduler and workers == 1:
        yield InProcess()
        return
    distributed = _dask()
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f'no Dask scheduler at {scheduler}: {exc}; start one with '
                              '"dask scheduler" and workers with "dask worker ADDRESS"') from None
        try:
            yield DaskEvaluator(client)
        finally:
            client.close()
        return
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                       processes=True, dashboard_address=None)
    client = distributed.Client(cluster)
    try:
        yield DaskEvaluator(client)
    finally:
        client.close()
        cluster.close()
