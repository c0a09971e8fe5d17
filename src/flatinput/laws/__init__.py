"""The control laws: compensators, flat-input controllers, baselines and NMPC, the
registry that says which engine and export runs each, the loop description
``LoopSpec`` and the per-sample step as printable pieces."""
