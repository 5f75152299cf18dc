"""twolink_ros."""
