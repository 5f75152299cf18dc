# colcon reads this file when run from ros2_ws/: the packages live in ../src.
build:
  base-paths: ["../src"]
test:
  base-paths: ["../src"]
list:
  base-paths: ["../src"]
