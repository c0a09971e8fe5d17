"""The symbolic flat-input design (docs/method.md, sections 1-4) and its products: Lie
derivatives, inversion, zero sets, internal dynamics, its printing, and the
numeric kernels the engines run."""
