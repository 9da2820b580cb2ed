# Parameters of planner_node, loaded with:
#   ros2 run pfaco_ros planner_node --ros-args --params-file <share>/pfaco_ros/config/planner.yaml
# Every field of pfaco_ros.core.settings.Settings is also a parameter `colony.<field>`
# (see docs/ros_interface.md); fields left out here keep the tuned defaults of the core.
# world_file is not set here: its default is the installed config/worlds/paper_city.yaml.
# Keyed for a planner_node in any namespace (--ros-args -r __ns:=/uav1): a plain
# 'planner_node:' key only matches /planner_node.
/**/planner_node:
  ros__parameters:
    planner: pfaco              # pfaco | aco | astar
    seed: 0                     # -1: a fresh seed for every plan
    max_planning_time: 10.0     # [s], 0 = no limit; the best path so far is returned
    smooth: true                # fcl-checked shortcuts of the grid path
    path_orientation: yaw_pitch # yaw_pitch | yaw
    goal_tolerance: 0.0         # [m], for goal_pose (the service uses its request's)
    map_frame: map
    robot_radius: 0.3           # [m], for worlds from messages and map_server/OctoMap files
    bounds_min: [-2.0, -6.0, 0.0]   # [m], volume of obstacles / obstacle_markers worlds
    bounds_max: [10.0, 20.0, 6.0]
    resolution: 0.5             # [m]
    max_cells: 50000000
    occupied_threshold: 65      # OccupancyGrid value counted as an obstacle (1..100)
    allow_unknown: true         # unknown (-1) map cells are free
    allow_unknown_3d: false     # unknown OctoMap voxels are obstacles (stay in the scan)
    lifecycle: false            # true: a managed node (~/change_state), plans only when active
    autostart: true             # with lifecycle: configure and activate at start
    colony:
      ants: 50
      iterations: 50
    # QoS of any topic can be overridden (read-only, at start-up), e.g. a reliable cloud:
    # qos_overrides:
    #   /obstacles:
    #     subscription:
    #       reliability: reliable
    #       depth: 1
