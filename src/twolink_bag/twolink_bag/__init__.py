"""twolink_bag: recording, reading and recovering rosbag2 bags."""
