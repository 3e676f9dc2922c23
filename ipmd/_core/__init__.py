"""The foundation every layer may use, and which imports no other part of ipmd: argument checks
(``validate``), atomic writes (``io``), the repository's paths (``paths``), floating-point and BLAS
settings (``floating``), the compiled per-transition kernels (``compiled``) and the version."""
