"""The ``vmap`` command line: train, eval, sweep, plot and runs, over a registry of runs in ``runs/``."""
