"""Bounds that the configs and the Python API share (a light module: no pydantic)."""

#: the most CPU threads a ``threads`` key or argument takes: more are a typo
#: (``threads=100000`` had started 32,000 OS threads and hung), not a machine
MAX_THREADS = 256

#: the most frames a dataset may have (10 million frames are about 6.5 TB of PNGs); a larger
#: ``frames`` is a typo that had hung ``vlink synth`` planning its work
MAX_FRAMES = 10_000_000
