"""The retargeting methods, each behind one small interface (`base.Method`: configure, fit,
graph, normalisation, checkpoint check) and listed once in `registry.METHODS`: `anchored`
(closed form), `gcn` (the paper's graph convolutions on the anchored latent) and `paper` (the
paper's method as published), with what they share (`align`, `baselines`).
"""
