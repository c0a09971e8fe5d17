"""Support every layer uses: time budgets of the symbolic steps, atomic result files,
and ``Derived``, what other modules derive from an object, kept with it."""
