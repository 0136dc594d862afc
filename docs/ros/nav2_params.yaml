# nav2 (humble / jazzy) parameters for a map written by `vinemap build`.
#   ros2 launch nav2_bringup bringup_launch.py map:=maps/sample_tile.yaml params_file:=docs/ros/nav2_params.yaml
# Only the parts that depend on the vinemap map are given; merge them into your robot's own params file.
map_server:
  ros__parameters:
    # the YAML vinemap writes (it names its NAME.TAG.pgm) (mode trinary, occupied_thresh 0.65, free_thresh 0.196)
    yaml_filename: "maps/sample_tile.yaml"
    topic_name: "map"
    frame_id: "map"

global_costmap:
  global_costmap:
    ros__parameters:
      global_frame: map
      robot_base_frame: base_link
      resolution: 0.25            # = the map's resolution (vinemap info MAP.yaml)
      robot_radius: 0.35          # the same radius as `vinemap check --robot-radius`
      track_unknown_space: true   # vinemap's unknown cells (205) stay unknown
      plugins: ["static_layer", "inflation_layer"]
      static_layer:
        plugin: "nav2_costmap_2d::StaticLayer"
        map_subscribe_transient_local: true
      inflation_layer:
        plugin: "nav2_costmap_2d::InflationLayer"
        inflation_radius: 0.55
        cost_scaling_factor: 3.0

planner_server:
  ros__parameters:
    expected_planner_frequency: 1.0
    planner_plugins: ["GridBased"]
    GridBased:
      plugin: "nav2_navfn_planner::NavfnPlanner"
      tolerance: 0.25
      use_astar: true             # like vinemap's grid A*
      allow_unknown: false        # like `vinemap check --unknown obstacle` (the default)
