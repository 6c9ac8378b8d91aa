# Paper 001: haze alone, the averaging filter on Cb and Cr
name: haze
banks: [haze_cbcr]
n_features: 76   # 19 blocks x base energies; checked at run time
