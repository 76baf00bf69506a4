# Parameters of the generator node, every one with its default:
#   ros2 run stable_vf_ros generator --ros-args --params-file generator.yaml -p model_path:=model.json
# test/test_generator_node.py keeps this file in sync with the node.
stable_vf_generator:
  ros__parameters:
    # Model file written by the trainer (required).
    model_path: ''
    # Command rate, Hz.
    rate_hz: 100.0
    # 'twist': TwistStamped on cmd_twist; 'pose': PoseStamped on cmd_pose.
    output: 'twist'
    # Stop when no pose arrived for this long, s.
    pose_timeout: 0.1
    # Norm limit of the linear velocity, model units/s (0: none).
    max_linear_speed: 0.25
    # Norm limit of the angular velocity, rad/s (0: none).
    max_angular_speed: 1.0
    # Factor applied to the learned field.
    speed_scale: 1.0
    # Within this distance of the goal the field command is zero.
    goal_tolerance: 0.005
    # Pose mode: integration horizon of the target, s.
    lookahead: 0.1
    # Pose mode: RK4 steps over the look-ahead.
    substeps: 4
    # Expected frame of poses and goals; '' uses the model frame.
    frame_id: ''
    # k in omega = -k log(q q_goal^-1), 1/s (0: orientation free).
    orientation_gain: 1.0
    # First-order gain on position axes outside the model, 1/s.
    off_axis_gain: 1.0
    # Rate of ~/planned_path, Hz (0: off).
    path_rate_hz: 2.0
    # Time covered by ~/planned_path, s.
    path_horizon: 5.0
    # Integration steps of ~/planned_path.
    path_points: 100
    # Run a model without a stability certificate.
    allow_uncertified: false
    # Start enabled; false waits for ~/enable true.
    start_enabled: true
    # 'thread': own loop thread that also takes the poses; 'executor': rclpy timer and pose callback.
    timer_mode: 'thread'
