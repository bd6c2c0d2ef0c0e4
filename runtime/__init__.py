"""vlink.runtime."""
