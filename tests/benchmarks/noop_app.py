"""The sweep's Hydra app with a task that does nothing: what a job costs before it works.

``python tests/benchmarks/noop_app.py -m <overrides>`` does what ``python -m replication.run``
does before and around a job (:func:`replication.run.main`: every sweep value's config composed
and validated once, then Hydra on ``replication.conf`` with the same defaults, callbacks,
launcher, output folders and job logging), with a task that returns at once. A multirun of it
times Hydra's fixed cost per job: the compose of each job's config, the launcher's process
pool, the output folder and ``.hydra/`` files, the logging set-up. ``test_bench_hydra.py``
runs it.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="pkg://replication.conf", config_name="config")
def app(cfg: DictConfig) -> float:
    """Nothing: the job's cost is Hydra's alone."""
    return 0.0


if __name__ == "__main__":
    import sys

    from replication.run import check_overrides

    check_overrides(sys.argv[1:])
    app()
