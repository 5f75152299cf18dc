"""twolink_trajectory."""
