"""The drive protocol: drive.dbc is the single source of truth; codec.py encodes and decodes with
the packers that packers.py builds from it (cantools loads it and is their test oracle)."""
