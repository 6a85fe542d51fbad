"""The Monte Carlo sweep: the grid, the compiled executor, the backends, the cost, the runner.

Not called ``sweep``: that name is the public function ``uavwind.sweep``, which a subpackage
of the same name would replace as an attribute of the package once imported.
"""
