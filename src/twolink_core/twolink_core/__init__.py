"""twolink_core: the ROS-free model of the two-link arm (paper eq. 1-42)."""
