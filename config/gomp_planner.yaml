# Default parameters of the gomp_planner node and of gomp_replay (`--params-file`).
# Planning frame: base_link (z up). Units: metres, radians, seconds. Poses are [x, y, z, qx, qy, qz, qw].
# The scene these defaults describe: a UR5 on a table, a bin in front of it around x = 0.5 m, a depth
# camera 0.8 m above the table looking straight down into the bin, a place bin to the robot's left. It is
# the cell of the bundled sample scene (test/data/sample, `make demo`); tools/make_test_data.py keeps the
# camera, place and boxes below in step with it.
gomp_planner:
  ros__parameters:
    robot:
      # Order of the joints in the published trajectory (the UR driver's names).
      joint_names:
        - shoulder_pan_joint
        - shoulder_lift_joint
        - elbow_joint
        - wrist_1_joint
        - wrist_2_joint
        - wrist_3_joint
      # Prepended to every joint name (ur_robot_driver's tf_prefix, e.g. "ur_").
      tf_prefix: ""
      # Where the robot (chain, kinematics, collision meshes) comes from: bundled (example-robot-data's CB3
      # UR5), topic (/robot_description, as robot_state_publisher and the UR driver's launch publish the
      # calibrated description) or file (description_file below, a URDF path).
      description_source: bundled
      description_file: ""
      # TCP pose in tool0 [x y z qx qy qz qw]: 15 cm out along the flange axis, same orientation.
      tcp_offset: [0.0, 0.0, 0.15, 0.0, 0.0, 0.0, 1.0]
      # Joint velocity limits, rad/s (pi each; the UR5 URDF says 3.15/3.2).
      velocity_limits: [3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793, 3.141592653589793]
      # Joint acceleration limits, rad/s^2.
      acceleration_limits: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
      # Planning frame: every pose above and below is in it.
      base_frame: base_link
      # The gripper's body as boxes in the TCP frame, 6 numbers each: centre x y z, size x y z (m); TCP z is
      # the approach, so the body is at negative z. Here one box from the flange (z = -0.15) to the finger
      # roots (z = -0.05), 8 cm across the jaws (TCP x) and 5 cm deep. The fingers themselves are points
      # (planner.gripper_half_width, planner.finger_length).
      gripper_boxes: [0.0, 0.0, -0.10, 0.08, 0.05, 0.10]

    planner:
      # Trajectory time step, s: the UR5 (CB3) control period, 125 Hz.
      t_step: 0.008
      # Rotation allowed either way about the grasp axis (TCP x), rad.
      grasp_rotation_limit: 0.785
      # Rotation allowed either way about the place approach axis (TCP z), rad.
      place_rotation_limit: 3.141592653589793
      # How far the held object may hang below the TCP, m.
      object_extent: 0.06
      # Wall time per request, s: the best plan found by then is returned.
      time_budget: 2.0
      # Worker processes; 0 = one per CPU core.
      workers: 0
      # Margin kept above obstacles (depth map and boxes) by the gripper's points and the held object, m.
      clearance: 0.01
      # Margin kept from obstacles by the arm's links and the gripper's body (their collision geometry), m.
      robot_clearance: 0.005
      # Fingertip offset from the TCP along the grasp axis (half the opening), m.
      gripper_half_width: 0.045
      # Finger length above the TCP, m: the fingers must clear the scene too.
      finger_length: 0.05
      # Oldest depth image a plan may use, s.
      max_depth_age: 1.0
      # Largest joint distance from /joint_states to the trajectory start for publishing it, rad.
      start_tolerance: 0.01
      # QP backend: "piqp" (interior point, ~5x faster on these QPs) or "osqp" (ADMM).
      qp_solver: piqp
      # The approach (a PlanPick request with approach: true): the pre-grasp this far back along the
      # grasp's approach axis, m, then a straight descent to the grasp at a TCP speed of at most approach_speed, m/s.
      approach_distance: 0.10
      approach_speed: 0.25
      # A request for the approach without a start state starts from the latest /joint_states, if no older, s.
      max_joint_state_age: 0.5

    camera:
      # Depth optical frame in base_link: 0.8 m above the table over the bin, looking straight down
      # (optical z = -base z; a rotation of pi about x: quaternion [1, 0, 0, 0]).
      pose_in_base: [0.5, -0.1, 0.8, 1.0, 0.0, 0.0, 0.0]
      # frame_id of the depth image; a grasp PoseArray in this frame is moved to base_link with pose_in_base.
      frame_id: camera_depth_optical_frame

    place:
      # TCP pose at placement: over the place bin to the robot's left, TCP z (approach) pointing down.
      pose: [0.1, 0.55, 0.277133, 1.0, 0.0, 0.0, 0.0]

    obstacles:
      # Static axis-aligned boxes in base_link, 6 numbers each: centre x y z, size x y z.
      # Here the place bin: its floor and four walls. `boxes: []` (or leaving the key out) means none.
      boxes: [0.1, 0.55, 0.005, 0.3, 0.25, 0.01, -0.055, 0.55, 0.0660666, 0.01, 0.27, 0.132133, 0.255, 0.55, 0.0660666, 0.01, 0.27, 0.132133, 0.1, 0.42, 0.0660666, 0.3, 0.01, 0.132133, 0.1, 0.68, 0.0660666, 0.3, 0.01, 0.132133]

    # Input QoS: the depth image and camera info subscriptions take the reliability and durability their
    # publishers offer (as `ros2 bag record` does; best effort when they differ), so a reliable camera
    # (realsense2_camera's default) and a best-effort one are both heard without a setting. To fix a policy
    # instead, the standard overrides, by resolved (remapped) topic name (README "Large images and QoS"):
    # qos_overrides:
    #   /camera/depth/image_rect_raw:
    #     subscription:
    #       reliability: reliable   # or best_effort; also durability, history, depth (1: the newest only)
