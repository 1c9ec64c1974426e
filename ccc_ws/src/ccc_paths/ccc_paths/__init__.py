"""ccc_paths."""
