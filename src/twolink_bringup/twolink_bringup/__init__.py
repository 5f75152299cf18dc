"""twolink_bringup: the parameter file, the launch description and the node container."""
