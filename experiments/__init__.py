"""One module per experiment of the paper, each runnable as ``python -m experiments.NAME``."""
