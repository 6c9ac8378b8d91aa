"""Hydra's basic sweeper, checking a batch with fewer composes (``hydra/sweeper=covering``).

Hydra only loads sweepers from the ``hydra_plugins`` namespace, so the class lives here; what it
composes is decided by :func:`replication.sweep_check.covering_jobs`.
"""

from __future__ import annotations

from collections.abc import Sequence

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

from replication.sweep_check import covering_jobs

__all__ = ["CoveringSweeper"]


class CoveringSweeper(BasicSweeper):
    """:class:`BasicSweeper` whose pre-launch check composes one job per override, not all.

    Same parameters, sweep order, batches and launchers as the basic sweeper; only
    ``validate_batch_is_legal`` differs: it composes the jobs of
    :func:`~replication.sweep_check.covering_jobs`, in which every override of the batch occurs,
    and raises what the first failing compose raises, before any job of the batch runs.
    """

    def validate_batch_is_legal(self, batch: Sequence[Sequence[str]]) -> None:
        super().validate_batch_is_legal([batch[i] for i in covering_jobs(batch)])
