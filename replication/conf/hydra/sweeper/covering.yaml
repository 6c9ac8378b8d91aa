# Hydra's basic sweeper (same parameters and order), whose check before a batch runs composes
# one job per distinct override instead of every job (replication/sweep_check.py)
_target_: hydra_plugins.replication_sweeper.CoveringSweeper
max_batch_size: null
params: null
