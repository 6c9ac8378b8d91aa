# One run: split -> features -> per-row least squares -> metrics, on one cue variant.
#   python -m replication.run cue=haze split.seed=3
#   python -m replication.run -m split.seed=0,1,2,3,4 cue=glob(*)
defaults:
  - dataset: synthetic
  - cue: saxena_nb
  - features: default
  - model: least_squares
  - split: random
  - override hydra/launcher: local_parallel
  - override hydra/sweeper: covering
  - _self_

# shared on-disk caches (feature energies per image, Gram matrices per split)
cache_dir: .cache
# worker processes for feature extraction (null: all cores)
workers: null
# BLAS threads for this run (null: leave as is; sweeps cap it per joblib worker). Not part of a
# run's identity: it moves numbers by rounding only; provenance.json records the threads a run had
blas_threads: null
# progress bars (shown only on a terminal)
progress: true

# A run folder is named <cue>_<features.name>_<split.name>_<run_id>: the readable part names the
# experiment's own axes, run_id hashes every result-shaping leaf of the resolved config
# (replication/identity_of_run.py), so runs that differ in any other setting never share a folder.
# The callback only loads that module, which registers the ${run_id:} resolver (in sweep workers too).
hydra:
  callbacks:
    run_id:
      _target_: replication.identity_of_run.RegisterRunId
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${cue.name}_${features.name}_${split.name}_${run_id:}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${cue.name}_${features.name}_${split.name}_${run_id:}
  job:
    chdir: false
