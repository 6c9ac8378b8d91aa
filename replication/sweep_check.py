"""Which jobs of a sweep batch to compose before any of them runs.

Hydra's basic sweeper composes every job of a batch before launching it, so that a config that
cannot be composed fails the sweep before any job starts; the launcher then composes every job
again. A config fails to compose because of one of its overrides (a missing option, a value of
the wrong type), so composing a set of jobs in which every override of the batch occurs at
least once finds those failures just as early, at a fraction of the cost: 6 composes instead of
30 for the papers' sweep (6 cues x 5 seeds). A failure that only a combination of two overrides
causes is still caught, by the launcher when it composes that job, before that job runs.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["covering_jobs"]


def covering_jobs(batch: Sequence[Sequence[str]]) -> list[int]:
    """Indices of jobs of ``batch`` in which every override of the batch occurs at least once.

    Greedy set cover: each step takes the job with the most overrides not yet covered (the
    earliest on a tie), so the result depends only on ``batch``.

    Parameters
    ----------
    batch : sequence of sequence of str
        Each job's overrides, e.g. ``[["cue=haze", "split.seed=0"], ...]``.

    Returns
    -------
    list of int
        Increasing job indices; ``[]`` for an empty batch, ``[0]`` when the first job holds
        every override (e.g. a single job).
    """
    jobs = [frozenset(job) for job in batch]
    todo = frozenset().union(*jobs)
    chosen: list[int] = []
    while todo or (not chosen and jobs):
        best = max(range(len(jobs)), key=lambda i: (len(jobs[i] & todo), -i))
        chosen.append(best)
        todo -= jobs[best]
    return sorted(chosen)
