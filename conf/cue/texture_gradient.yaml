# Paper 001: texture gradient alone, the 6 Nevatia-Babu masks on Y
name: texture_gradient
banks: [nb_y]
n_features: 228   # 19 blocks x base energies; checked at run time
