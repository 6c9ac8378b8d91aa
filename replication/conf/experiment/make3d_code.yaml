# @package _global_
# The papers' variants with the public Make3D code's feature conventions (rounded YCbCr, 'valid'
# filtering with edge copy, the code's mask scaling), over the five split seeds: shows whether
# the papers' conclusions depend on these choices.
#   python -m replication.run -m +experiment=make3d_code
defaults:
  - override /features: make3d_code
hydra:
  sweeper:
    params:
      # seeds outermost: a seed's variants run next to each other, each solving a sub-block of
      # the same Gram (a process reads it once for them)
      split.seed: 0,1,2,3,4
      cue: saxena_nb,canny,haze,texture_energy,texture_gradient,baseline
