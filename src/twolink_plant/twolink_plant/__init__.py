"""twolink_plant."""
