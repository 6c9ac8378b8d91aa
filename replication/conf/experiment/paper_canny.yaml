# @package _global_
# Paper 000's Tables 1-2: Nevatia-Babu (646) vs Canny (456), over five split seeds.
#   python -m replication.run -m +experiment=paper_canny
hydra:
  sweeper:
    params:
      # seeds outermost: a seed's variants run next to each other, each solving a sub-block of
      # the same Gram (a process reads it once for them)
      split.seed: 0,1,2,3,4
      cue: saxena_nb,canny
