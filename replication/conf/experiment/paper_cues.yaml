# @package _global_
# Paper 001's Tables 1-2: haze (76), texture energy (342), texture gradient (228) alone.
#   python -m replication.run -m +experiment=paper_cues
hydra:
  sweeper:
    params:
      # seeds outermost: a seed's variants run next to each other, each solving a sub-block of
      # the same Gram (a process reads it once for them)
      split.seed: 0,1,2,3,4
      cue: haze,texture_energy,texture_gradient
