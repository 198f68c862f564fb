"""The tensor cache: fixed-shape, AV-centric arrays per split, memory-mappable ``.npy``."""
