"""`--config paper`: the paper's method as published (Dou & Mukai). By concern: its networks
(`model`), hyper-parameters (`config`), what its checkpoint holds and the graph it exports
(`state`), where it runs (`runtime`: device, torchrun, signals), its training log (`log`), the
training loop (`trainer`) and its entry in the registry (`method`)."""
