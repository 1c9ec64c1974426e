"""ccc_controller."""
