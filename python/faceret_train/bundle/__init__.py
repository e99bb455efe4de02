"""The model bundle as the engine reads it (docs/bundle.md): its format and the graph's input
and output names (`format`), the PyTorch module every method's graph is (`graph`), writing its
files (`write`), reading and checking them as the Rust engine does and running its model
(`read`)."""
