"""The ``vmap`` commands, one module each: train, eval, sweep, plot and runs."""
