"""The offline corpus: action families, generation, HDF5 storage, the training-window reader
and audits (see docs/data.md)."""
