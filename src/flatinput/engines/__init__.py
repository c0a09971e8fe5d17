"""The engines that run a ``LoopSpec``: ``simulate()`` (the Python engine), the
numba kernels and their cache, and the reference trajectories they follow."""
