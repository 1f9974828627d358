"""Checks of the paper's convergence section: the threshold C and the T^beta contraction claim."""
