# Deterministic random split, stratified by environment when categories exist.
seed: 0
n_train: 300
n_test: 100
stratify: true
file: null          # a split.json from an earlier run fixes the split instead
