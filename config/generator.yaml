# Parameters of the generator node, every one with its default:
#   ros2 run stable_vf_ros generator --ros-args --params-file generator.yaml -p model_path:=model.json
# Rendered from stable_vf_ros/runtime/config.py (test/package/test_config_files.py).
stable_vf_generator:
  ros__parameters:
    # Model file written by the trainer (required unless model_paths is given).
    model_path: ''
    # Skill library: model files and/or directories of *.json models, one skill each, named by the model's report 'skill' entry or its file stem (same frame and space).
    model_paths: []
    # The skill to run ('': model_path's, else the library's first); a change switches at rest, or through a stop while moving.
    skill: ''
    # Command rate, Hz. Allowed: > 0 and <= 5000.
    rate_hz: 100.0
    # 'twist': TwistStamped on cmd_twist; 'pose': PoseStamped on cmd_pose (task-space models); 'joint_velocity': std_msgs/Float64MultiArray on /forward_velocity_controller/commands; 'joint_trajectory': a one-point trajectory_msgs/JointTrajectory on /joint_trajectory_controller/joint_trajectory (joint-space models; both read sensor_msgs/JointState on joint_states). Allowed: 'twist' or 'pose' or 'joint_velocity' or 'joint_trajectory'.
    output: 'twist'
    # Task-space models: 'topic' reads PoseStamped on current_pose; 'tf' the pose of ee_frame in base_frame composed from /tf and /tf_static (as robot_state_publisher publishes it), stamped with the chain's latest common time. Allowed: 'topic' or 'tf'.
    pose_source: 'topic'
    # TF input: the frame the pose is expressed in; '' uses the model frame (it must be the model frame).
    base_frame: ''
    # TF input: the end-effector frame whose pose is the state (required with pose_source 'tf').
    ee_frame: ''
    # TF input: a moving link whose newest transform is older than this is stale (no pose, so the pose watchdog stops with the link named), s. Allowed: > 0 and <= 10.
    tf_timeout: 0.1
    # A TF frame whose pose is the goal, re-read with every TF message (a moving object: the attractor and Omega follow it); '': the model's goal, or goal messages.
    goal_frame: ''
    # goal_frame: fastest goal speed taken, as a fraction of the linear speed limit (max_linear_speed, or the hard cap when 0); a faster goal is held (goal_rejected). Allowed: > 0 and <= 1.
    goal_speed_fraction: 0.5
    # goal_frame: the current state must stay this fraction of its sides inside the moved Omega, or the goal pose is held (goal_rejected). Allowed: 0 to 0.4.
    goal_margin: 0.02
    # Stop when no pose arrived for this long, s. Allowed: > 0 and <= 10.
    pose_timeout: 0.1
    # After a stale_pose stop: 'resume' runs again after resume_ticks fresh poses (newer stamps, inside Omega, no jump); 'latch' waits for ~/reset. Allowed: 'resume' or 'latch'.
    stale_pose: 'resume'
    # Fresh poses in a row that resume after a stale_pose stop. Allowed: 1 to 100.
    resume_ticks: 3
    # Largest step between two poses that still resumes, as a fraction of the diagonal of Omega (a larger one latches the stale_pose stop until ~/reset). Allowed: > 0 and <= 1.
    resume_jump: 0.05
    # Norm limit of the linear velocity, model units/s (0: none; the hard cap of 10x the fastest demonstrated speed always holds). Allowed: >= 0.
    max_linear_speed: 0.25
    # Norm limit of the angular velocity, rad/s (0: none; the hard cap always holds). Allowed: 0 to 25.1327.
    max_angular_speed: 1.0
    # Joint outputs: norm limit of the joint velocity vector, rad/s (0: none; the hard cap always holds). Allowed: >= 0.
    max_joint_speed: 0.5
    # Joint outputs: the joints the controller expects, in its order (its 'joints' parameter); must equal the model's joints (checked at start). Empty: the model's.
    joints: []
    # Factor applied to the learned field. Allowed: 0 to 10.
    speed_scale: 1.0
    # Within this distance of the goal the field command is zero. Allowed: >= 0.
    goal_tolerance: 0.005
    # Pose mode: integration horizon of the target, s. Allowed: > 0 and <= 10.
    lookahead: 0.1
    # Pose mode: RK4 steps over the look-ahead. Allowed: 1 to 1000.
    substeps: 4
    # Expected frame of poses and goals; '' uses the model frame.
    frame_id: ''
    # k in omega = -k log(q q_goal^-1), 1/s (0: orientation free); unused by pose-space models (learned orientation), whose angular velocity comes from the field. Allowed: 0 to 100.
    orientation_gain: 1.0
    # First-order gain on position axes outside the model, 1/s. Allowed: 0 to 100.
    off_axis_gain: 1.0
    # Rate of ~/planned_path, Hz (0: off). Allowed: 0 to 1000.
    path_rate_hz: 2.0
    # Rate of ~/markers (Omega, goal, a sparse arrow field, the state), Hz (0: off). Allowed: 0 to 100.
    markers_rate_hz: 2.0
    # Time covered by ~/planned_path, s. Allowed: > 0 and <= 3600.
    path_horizon: 5.0
    # Integration steps of ~/planned_path. Allowed: 1 to 100000.
    path_points: 100
    # Run a model without a stability certificate.
    allow_uncertified: false
    # Start enabled; false waits for ~/enable true.
    start_enabled: true
    # Configure and activate the managed (lifecycle) node at start, as a plain node runs; false: wait for the lifecycle transitions (configure, activate).
    autostart: true
    # Run only models signed with this key file (the trainer's signing_key_file); '': signatures are not checked.
    require_signature_key_file: ''
    # Static obstacles YAML (doc/obstacles.md), avoided besides those on the obstacles topic; '': none.
    obstacles_file: ''
    # Safety margin added to every obstacle, model units (doc/obstacles.md). Allowed: >= 0.
    obstacle_margin: 0.0
    # Influence distance of the avoidance, x each inflated obstacle's largest half-extent (beyond it the field is left alone). Allowed: > 0 and <= 100.
    obstacle_influence: 1.0
    # 'executor': rclpy timer and pose callback; 'thread': own loop thread that takes the poses itself (opt-in for 1 kHz, relies on rclpy internals). Allowed: 'executor' or 'thread'.
    timer_mode: 'executor'
