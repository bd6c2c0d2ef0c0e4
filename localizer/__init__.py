"""vlink.localizer."""
