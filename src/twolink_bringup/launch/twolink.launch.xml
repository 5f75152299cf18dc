<?xml version="1.0"?>
<!--
  The twolink graph: plant, encoder/PWM driver bridge, controller, trajectory generator
  (and the recorder). On a full Jazzy install:
    ros2 launch twolink_bringup twolink.launch.xml [mode:=realtime] [namespace:=arm2]
        [params_file:=/path/to/twolink.yaml] [record:=true bag:=runs/my_bag]
        [isolated:=true] [respawn:=true]
  By default the nodes run composed in one container process under one executor (the
  fastest arrangement: no process hand-offs); isolated:=true starts one process per node.
  Without ros2 launch, `twolink up` starts the same processes from the same file.
-->
<launch>
  <arg name="namespace" default="twolink" description="namespace of the whole graph"/>
  <arg name="params_file" default="$(find-pkg-share twolink_bringup)/config/twolink.yaml"
       description="parameter file (ros__parameters form)"/>
  <arg name="mode" default="lockstep" description="lockstep or realtime"/>
  <arg name="record" default="false" description="also run the recorder"/>
  <arg name="bag" default="" description="recorder output (default bags/twolink_TIME)"/>
  <arg name="isolated" default="false" description="one process per node"/>
  <arg name="respawn" default="false" description="restart a process that exits"/>
  <arg name="respawn_delay" default="4.0" description="seconds before a respawn: longer than the graph's 3 s DDS lease, so the dead process has left the graph (one started sooner takes its participant id and ports, and now and then never works)"/>

  <group unless="$(var isolated)">
    <!-- no name: a __node remap would rename every node in the container -->
    <node pkg="twolink_bringup" exec="container" namespace="$(var namespace)"
          output="screen" respawn="$(var respawn)" respawn_delay="$(var respawn_delay)"
          args="--nodes driver_bridge,controller,trajectory_generator,plant">
      <param from="$(var params_file)"/>
      <param name="timing.mode" value="$(var mode)"/>
    </node>
  </group>

  <group if="$(var isolated)">
    <node pkg="twolink_control" exec="driver_bridge" name="driver_bridge"
          namespace="$(var namespace)" output="screen" respawn="$(var respawn)"
          respawn_delay="$(var respawn_delay)">
      <param from="$(var params_file)"/>
      <param name="timing.mode" value="$(var mode)"/>
    </node>
    <node pkg="twolink_control" exec="controller" name="controller"
          namespace="$(var namespace)" output="screen" respawn="$(var respawn)"
          respawn_delay="$(var respawn_delay)">
      <param from="$(var params_file)"/>
      <param name="timing.mode" value="$(var mode)"/>
    </node>
    <node pkg="twolink_trajectory" exec="trajectory_generator" name="trajectory_generator"
          namespace="$(var namespace)" output="screen" respawn="$(var respawn)"
          respawn_delay="$(var respawn_delay)">
      <param from="$(var params_file)"/>
      <param name="timing.mode" value="$(var mode)"/>
    </node>
    <node pkg="twolink_plant" exec="plant" name="plant"
          namespace="$(var namespace)" output="screen" respawn="$(var respawn)"
          respawn_delay="$(var respawn_delay)">
      <param from="$(var params_file)"/>
      <param name="timing.mode" value="$(var mode)"/>
    </node>
  </group>

  <node pkg="twolink_bag" exec="recorder" name="recorder" if="$(var record)"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="recorder.output" value="$(var bag)"/>
  </node>
</launch>
