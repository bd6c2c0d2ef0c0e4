"""vlink.controller."""
