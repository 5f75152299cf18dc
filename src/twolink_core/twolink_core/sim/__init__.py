"""The closed loop without ROS: the offline simulation on the lockstep schedule the graph
runs (:mod:`.simulation`), the compiled batch over many arms (:mod:`.batch`) and the
tracking figures both report (:mod:`.metrics`). May import control, model, timing and
the kernel."""
