"""MEGA and OMEGA (Pitis et al., ICML 2020): minimum-density goals among achieved goals."""
