"""The node graph as data, ROS-free: how nodes are spread over processes
(:mod:`.arrangement`) and what a node's diagnostics say (:mod:`.health`). May import only
the base modules."""
