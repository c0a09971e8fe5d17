"""Sweeps: scenario tables, chunk execution in processes or on Dask, the partial
folder an interrupted sweep resumes from, and the cached plan of a repeated sweep."""
