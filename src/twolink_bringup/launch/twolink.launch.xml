<?xml version="1.0"?>
<!--
  The twolink graph: plant, encoder/PWM driver bridge, controller, trajectory generator.
  On a full Jazzy install:
    ros2 launch twolink_bringup twolink.launch.xml [mode:=realtime] [namespace:=arm2]
        [params_file:=/path/to/twolink.yaml] [record:=true bag:=runs/my_bag]
  Without ros2 launch, `twolink up` starts the same processes from the same file.
-->
<launch>
  <arg name="namespace" default="twolink" description="namespace of the whole graph"/>
  <arg name="params_file" default="$(find-pkg-share twolink_bringup)/config/twolink.yaml"
       description="parameter file (ros__parameters form)"/>
  <arg name="mode" default="lockstep" description="lockstep or realtime"/>
  <arg name="record" default="false" description="also run the recorder"/>
  <arg name="bag" default="" description="recorder output (default bags/twolink_TIME)"/>

  <node pkg="twolink_bag" exec="recorder" name="recorder" if="$(var record)"
        namespace="$(var namespace)" output="screen">
    <param name="use_sim_time" value="true"/>
    <param name="recorder.output" value="$(var bag)"/>
  </node>

  <node pkg="twolink_control" exec="driver_bridge" name="driver_bridge"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="timing.mode" value="$(var mode)"/>
  </node>
  <node pkg="twolink_control" exec="controller" name="controller"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="timing.mode" value="$(var mode)"/>
  </node>
  <node pkg="twolink_trajectory" exec="trajectory_generator" name="trajectory_generator"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="timing.mode" value="$(var mode)"/>
  </node>
  <node pkg="twolink_plant" exec="plant" name="plant"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="timing.mode" value="$(var mode)"/>
  </node>
</launch>
