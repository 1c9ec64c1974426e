"""ccc_bringup."""
