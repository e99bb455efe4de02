"""`--config paper`: the paper's method as published (Dou & Mukai): its networks (`model`),
configuration (`config`), training loop (`trainer`) and its place in the registry (`method`)."""
