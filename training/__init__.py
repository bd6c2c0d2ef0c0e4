"""vlink.training."""
