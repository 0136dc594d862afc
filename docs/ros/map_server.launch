<!-- ROS 1 (noetic): serve a map written by `vinemap build` and plan on it with move_base.
     roslaunch docs/ros/map_server.launch map:=$(pwd)/maps/sample_tile.yaml -->
<launch>
  <!-- $(dirname) is this file's folder (roslaunch >= Lunar): the default is the repository's sample map -->
  <arg name="map" default="$(dirname)/../../maps/sample_tile.yaml"/>
  <!-- map_server reads the YAML vinemap writes (image, resolution, origin, negate, thresholds, mode) -->
  <node pkg="map_server" type="map_server" name="map_server" args="$(arg map)">
    <param name="frame_id" value="map"/>
  </node>
  <node pkg="move_base" type="move_base" name="move_base" output="screen">
    <param name="base_global_planner" value="global_planner/GlobalPlanner"/>
    <param name="GlobalPlanner/use_dijkstra" value="false"/>  <!-- A*, like vinemap's grid A* -->
    <param name="GlobalPlanner/allow_unknown" value="false"/>  <!-- unknown cells are obstacles, as in vinemap check -->
    <rosparam ns="global_costmap">
      global_frame: map
      robot_base_frame: base_link
      static_map: true
      robot_radius: 0.35           # the same radius as the vinemap check robot radius
      inflation_radius: 0.55
      track_unknown_space: true
    </rosparam>
  </node>
</launch>
