# No features: one bias per patch row (the floor every cue must beat)
name: baseline
banks: []
n_features: 0   # 19 blocks x base energies; checked at run time
