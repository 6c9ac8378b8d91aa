# Paper 001: texture energy alone, the 9 Laws masks on Y
name: texture_energy
banks: [laws_y]
n_features: 342   # 19 blocks x base energies; checked at run time
