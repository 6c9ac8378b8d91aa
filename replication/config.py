"""The configuration: Hydra groups shipped inside the package, composed, checked and expanded.

The YAML groups live in :mod:`replication.conf` (package data), so a plain ``pip install`` finds
them from any folder. Everything below the experiment boundary receives plain dicts
(:func:`compose_plain`), never a ``DictConfig``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from replication.errors import ConfigError

__all__ = [
    "CONF_MODULE",
    "compose_plain",
    "group_options",
    "plain",
    "sweep_jobs",
    "validate_config",
]

#: The package holding ``config.yaml`` and the groups (dataset, cue, features, model, split ...).
CONF_MODULE = "replication.conf"


def group_options(group: str) -> list[str]:
    """Option names of a config group, e.g. ``group_options("cue")`` -> ``["baseline", ...]``."""
    folder = resources.files(CONF_MODULE).joinpath(group)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def plain(cfg: Any) -> dict:
    """A DictConfig or mapping as plain nested dicts/lists, interpolations resolved."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return json.loads(json.dumps(cfg))


def _hydra_message(exc: Exception) -> str:
    # Hydra appends its search path; the first sentences say what is wrong
    return " ".join(str(exc).split("Config search path")[0].split())


def compose_plain(overrides: Sequence[str] = (), hydra: bool = False) -> dict:
    """Compose ``config.yaml`` with ``overrides`` (no sweeps) into a plain, resolved dict.

    Parameters
    ----------
    overrides : sequence of str
        Hydra overrides, e.g. ``["cue=haze", "split.seed=3"]``.
    hydra : bool
        Keep the ``hydra`` node (sweeper params, launcher); it is not resolved then.

    Raises
    ------
    ConfigError
        An override that does not compose, naming it.
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module=CONF_MODULE, version_base="1.3"):
            cfg = compose(
                config_name="config", overrides=list(overrides), return_hydra_config=hydra
            )
            if hydra:
                return OmegaConf.to_container(cfg, resolve=False)  # type: ignore[return-value]
            return plain(cfg)
    except (HydraException, OmegaConfBaseException) as exc:
        raise ConfigError(f"bad override ({' '.join(overrides)}): {_hydra_message(exc)}") from None


#: Fewest jobs worth composing in worker processes (a worker costs a fork and a first compose).
_PARALLEL_COMPOSE_MIN = 16


def compose_jobs(jobs: Sequence[Sequence[str]], processes: int | None = None) -> list[dict]:
    """:func:`compose_plain` of every job's overrides, in order.

    A Hydra compose takes about 0.1 s of one core; a sweep's jobs are composed in worker
    processes (forked, so they start with Hydra loaded), ``processes`` of them (default: one
    per CPU this process may use, never more than the jobs), when there are at least 16 jobs
    and this platform forks. Every job's result is the one :func:`compose_plain` gives it in
    this process.

    Raises
    ------
    ConfigError
        The first job (in order) that does not compose.
    """
    import multiprocessing as mp
    import os

    jobs = [list(j) for j in jobs]
    n = min(processes or len(os.sched_getaffinity(0)), len(jobs))
    if n < 2 or len(jobs) < _PARALLEL_COMPOSE_MIN or "fork" not in mp.get_all_start_methods():
        return [compose_plain(j) for j in jobs]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(n, mp_context=mp.get_context("fork")) as pool:
        return list(pool.map(compose_plain, jobs, chunksize=max(1, len(jobs) // (4 * n))))


def sweep_jobs(overrides: Sequence[str]) -> list[list[str]]:
    """The override list of every job a ``-m`` sweep with ``overrides`` would launch.

    Follows Hydra's basic sweeper: the experiment's ``hydra.sweeper.params`` first, then the
    command line; comma lists, ranges and ``glob(...)`` expand to their cartesian product.
    ``+experiment=a,b`` (which Hydra itself cannot sweep) gives the jobs of ``a`` then ``b``.

    Raises
    ------
    ConfigError
        An override that does not parse or compose.
    """
    from hydra import initialize_config_module
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    overrides = [o for o in overrides if not o.startswith("-")]
    experiments = [o for o in overrides if o.split("=")[0] == "+experiment" and "," in o]
    if experiments:  # several experiments: the union of their sweeps, one after the other
        (spec,) = experiments
        rest = [o for o in overrides if o != spec]
        names = spec.split("=", 1)[1].split(",")
        return [job for name in names for job in sweep_jobs([f"+experiment={name}", *rest])]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException as exc:
        raise ConfigError(f"bad override: {str(exc).splitlines()[0]}") from None
    fixed = [t for o, t in zip(parsed, overrides, strict=True) if not o.is_sweep_override()]
    params = compose_plain(fixed, hydra=True)["hydra"]["sweeper"].get("params") or {}
    combined = [f"{k}={v}" for k, v in params.items()] + list(overrides)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module=CONF_MODULE, version_base="1.3"):
            loader = GlobalHydra.instance().config_loader()
            swept = OverridesParser.create(config_loader=loader).parse_overrides(combined)
            batches = BasicSweeper.split_arguments(swept, max_batch_size=None)
    except HydraException as exc:
        raise ConfigError(f"bad override: {_hydra_message(exc)}") from None
    return [list(job) for batch in batches for job in batch]


def validate_config(cfg: Mapping) -> None:
    """Cheap checks of a resolved configuration; raises ConfigError naming the key."""
    from replication.data.splits import check_split_config
    from replication.features.cues import FeatureSettings, get_cue

    ds = cfg.get("dataset") or {}
    if ds.get("root") in (None, "", "???"):
        raise ConfigError("dataset.root is required: pass dataset.root=DIR (a Make3D folder)")
    root = Path(ds["root"])
    if not root.exists() and not ds.get("generate_if_missing"):
        raise ConfigError(f"dataset.root={root}: no such folder")
    if ds.get("on_bad", "raise") not in ("raise", "skip"):
        raise ConfigError(f"dataset.on_bad={ds.get('on_bad')!r}: use raise or skip")
    cue_cfg = cfg.get("cue") or {}
    cue = get_cue(cue_cfg.get("name"))
    if list(cue_cfg.get("banks", cue.banks)) != list(cue.banks):
        raise ConfigError(
            f"cue.banks={list(cue_cfg.get('banks'))} does not match variant {cue.name!r} "
            f"({list(cue.banks)}); add a cue/<name>.yaml for a new variant"
        )
    check_split_config(cfg.get("split") or {})
    m = cfg.get("model") or {}
    if m.get("target", "log") not in ("log", "linear"):
        raise ConfigError(f"model.target={m.get('target')!r}: use log or linear")
    ridge = m.get("ridge", 1e-6)
    if not isinstance(ridge, int | float) or isinstance(ridge, bool) or ridge < 0:
        raise ConfigError(f"model.ridge={ridge!r}: must be a number >= 0")
    FeatureSettings.from_mapping(cfg.get("features") or {})
