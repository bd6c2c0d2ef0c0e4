"""vlink.detector."""
