"""ccc_tools."""
