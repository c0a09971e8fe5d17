"""The model: the safe expression language, ``System`` from a model file or Python,
the built-in models, and numeric sampling of the design domain."""
