# Paper 000: the six Nevatia-Babu masks replaced by one Canny edge map
name: canny
banks: [laws_y, haze_cbcr, canny_y]
n_features: 456   # 19 blocks x base energies; checked at run time
