# @package _global_
# Every variant of both papers plus the bias-only baseline, five split seeds (what make replicate runs).
hydra:
  sweeper:
    params:
      # seeds outermost: a seed's variants run next to each other, each solving a sub-block of
      # the same Gram (a process reads it once for them)
      split.seed: 0,1,2,3,4
      cue: glob(*)
