"""One module a ``vmap`` command: train, eval, sweep, plot, export, report, runs."""
