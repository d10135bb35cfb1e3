"""File I/O shared by every stage: atomic writes, BOP-style JSON, PNG and EXR."""
