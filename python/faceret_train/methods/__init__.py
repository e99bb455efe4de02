"""The retargeting methods, each behind one small interface (`base.Method`: configure, fit,
graph, normalisation, checkpoint check) and listed once in `registry.METHODS`: `anchored`
(closed form), `gcn` (the paper's graph convolutions on the anchored latent) and `paper` (the
paper's method as published), with what they share (`align`, `baselines`).

This package's own module stays light: the command line reads the method names from here
without importing torch (the registry's modules do).
"""

METHOD_NAMES = ("anchored", "gcn", "paper")  # the registry's, checked by the tests
DEFAULT_METHOD = "anchored"
