"""ccc_stage_driver."""
