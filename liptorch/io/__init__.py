"""Bottom layer: atomic output files and output-path checks, meshes, safe npz reading, text decoding,
the one frame-rate parser and the data types several stages exchange."""
