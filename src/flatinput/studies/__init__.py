"""Studies built on runs and sweeps: controller comparisons and the paper's example."""
