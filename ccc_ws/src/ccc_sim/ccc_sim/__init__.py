"""ccc_sim."""
