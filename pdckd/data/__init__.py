"""Gait data: the embedded synthetic physics-based dataset and the Camargo et al. 2021 CSV loader."""
