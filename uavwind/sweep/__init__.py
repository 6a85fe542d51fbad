"""The Monte Carlo sweep: the grid, the compiled executor, the backends, the cost, the runner."""
