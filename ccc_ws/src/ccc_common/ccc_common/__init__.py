"""ccc_common."""
