"""twolink_control."""
