# Parameters of the trainer node, every one with its default:
#   ros2 run stable_vf_ros trainer --ros-args --params-file trainer.yaml -p "bags:=[demo_bag]" -p output:=model.json
# Rendered from stable_vf_ros/trainer/config.py (test/package/test_config_files.py).
stable_vf_trainer:
  ros__parameters:
    # Recordings to learn from: rosbag2 directories, .mcap / .db3 files or ROS 1 .bag files (string list).
    bags: []
    # Pose topic (PoseStamped, PoseWithCovarianceStamped, TransformStamped, Odometry); empty: the only pose-like topic, unless tf_parent/tf_child are set.
    topic: ''
    # TF parent frame: learn the pose of tf_child in this frame.
    tf_parent: ''
    # TF child frame (the end effector) when reading /tf.
    tf_child: ''
    # What the model learns: 'task' (positions of a pose topic or TF chain, metres), 'joint' (positions of a sensor_msgs/JointState topic, the joints' units, normally rad; topic empty: the only JointState topic) or 'auto' (joint when the recordings have joint states and no pose topic, else task; topic or tf_parent decide when set; the trainer logs which). In joint space the speed and distance parameters are in the joints' units. Allowed: 'auto' or 'task' or 'joint'.
    space: 'auto'
    # Task space: 'learned' (one coupled field of the position and the rotation vector r = log(q_goal^-1 q): the model space is 'pose' and the generator commands the learned angular velocity), 'goal_law' (position only; the generator turns to the goal orientation by its fixed law) or 'auto' (learned when the demonstrations turn by more than 5 deg from the goal orientation; the trainer logs which and why). Allowed: 'auto' or 'learned' or 'goal_law'.
    orientation: 'auto'
    # Learned orientation: largest allowed angle (deg) of a demonstration end orientation from the mean goal orientation (align_goals measures each demonstration from its own end orientation instead). Allowed: >= 0.
    goal_angle_tolerance: 10.0
    # Joint space: the joints the model uses, in order (empty: every joint that moves in the recordings, in message order; the trainer logs which).
    joints: []
    # Joint space: lower joint limits, one per model joint (empty: none). Omega is clipped to the limits; demonstrations outside them are an error.
    joint_lower: []
    # Joint space: upper joint limits, one per model joint (empty: none).
    joint_upper: []
    # Omega's lower corner in the model's axes (empty: from the data and workspace_margin); set together with workspace_high. Demonstrations and goal must lie inside.
    workspace_low: []
    # Omega's upper corner in the model's axes (empty: from the data).
    workspace_high: []
    # Position axes the model uses, in order: 2 or 3 of x, y, z, as a list (quote them: ['x', 'y']; a bare y is a boolean in ROS YAML) or a string such as xy.
    axes: ['x', 'y', 'z']
    # Frame the recordings must be in (empty: take it from the recordings, which must agree).
    frame_id: ''
    # Rate (Hz) the poses were taken at, for recordings without usable time stamps (e.g. zero stamps written by a script): pose #i gets the time i / sample_rate (0: use the recorded stamps). Allowed: >= 0.
    sample_rate: 0.0
    # A time gap between poses longer than this (s) separates demonstrations. Allowed: > 0.
    split_gap: 0.5
    # Speed below which the end effector is at rest, m/s (joint space: rad/s). Allowed: >= 0.
    pause_speed: 0.01
    # Angular speed (rad/s) below which the end effector is at rest as well (recordings with orientations; a turn in place is motion). 0: only the speed counts. Allowed: >= 0.
    pause_angular_speed: 0.05
    # A rest at least this long (s) separates demonstrations; rest at the start and end of each one is trimmed. Allowed: > 0.
    pause_duration: 0.5
    # Explicit demonstrations as [start, end, start, end, ...] in seconds from each recording's first pose (empty: split by gaps and pauses).
    time_windows: []
    # Demonstrations shorter than this (s) are dropped. Allowed: >= 0.
    min_duration: 0.2
    # Rate (Hz) of the uniform grid demonstrations are resampled to (0: recorded rate). Allowed: >= 0.
    resample_rate: 0.0
    # Savitzky-Golay differentiation window (s). Allowed: > 0.
    savgol_window: 0.1
    # Savitzky-Golay polynomial order. Allowed: 1 to 10.
    savgol_order: 2
    # Largest allowed distance (m; joint space: rad) of a demonstration end point from the goal. A run between rests that ends further away (a move back to a start in a teaching session) is not a demonstration: it is dropped and listed in the report. Allowed: >= 0.
    goal_tolerance: 0.01
    # The goal position, one value per entry of axes (joint space: per model joint), in the recordings' frame (empty: the mean end point of the demonstrations, or when the runs end at different places the end point most runs share within goal_tolerance, ties to the later run).
    goal: []
    # Keep every run between rests as a demonstration and translate each to end at the goal (the mean end point, or goal) instead of dropping the runs that end elsewhere.
    align_goals: false
    # Hidden neurons R of the network. Allowed: 1 to 100000.
    hidden_neurons: 100
    # Ridge regularisation epsilon of the readout. Allowed: > 0.
    regularization: 1.0
    # Candidate constraint samples N_C drawn in the workspace (and on its border) per iteration. Allowed: >= 1.
    samples_per_iteration: 1000
    # Cap on constraint-sampling iterations before training fails. Allowed: >= 1.
    max_iterations: 100
    # Workspace = bounding box of data and goal grown by this fraction of its largest side on every side. Allowed: > 0.
    workspace_margin: 0.1
    # Scale of the random input weights and biases (inputs normalised to the workspace). Allowed: > 0.
    input_gain: 6.0
    # Lyapunov candidate: auto (2-D: two neural candidates, the tube one and the cost-to-go one, each read out with tube samples that lead back to the demonstrations; the certified one whose reproductions of the training demonstrations follow them best wins, else a third neural candidate, then wsaqf, then quadratic; 3-D and up: wsaqf with 2 and 4 terms and quadratic with tube samples, quadratic without, each proven by the run-time filter, the one that reproduces the training demonstrations best wins), quadratic (the paper's L_P), neural (Neumann et al. 2013, follows demonstrations that first move away from the goal) or wsaqf (Khansari-Zadeh & Billard 2014: a few asymmetric quadratic terms, a fast fit). Allowed: 'quadratic' or 'neural' or 'wsaqf' or 'auto'.
    lyapunov: 'auto'
    # Regression samples around the demonstrations that teach the field to follow the nearest one and drift back to it: -1 (default) lets the Lyapunov candidate choose (auto: 1000 in its stages; an explicit candidate: none), 0 none (the paper's regression), n > 0 that many. Allowed: -1 to 100000.
    tube_samples: -1
    # Seed of the network weights and of constraint sampling. Allowed: >= 0.
    seed: 0
    # Prove stability on the whole workspace; if the proof fails nothing is written. false: skip it and write an uncertified model.
    certify: true
    # Stability proof when certify is true: grid (the cell cover of the learned field), filter (a run-time safety filter makes the executed field stable in any dimension; quadratic or wsaqf candidate) or auto (the grid up to 4-D, the filter where the grid does not certify or above). Allowed: 'auto' or 'grid' or 'filter'.
    proof: 'auto'
    # Model file to write (JSON); required.
    output: ''
    # Replace an existing model file and report.
    overwrite: false
    # Directory for <model>_report.yaml and .png (empty: next to the model).
    report_dir: ''
    # Draw the PNG report (false saves about a second).
    plot: true
    # Obstacles YAML (doc/obstacles.md) drawn over the streamlines of the PNG report, to check a cell layout before running. Empty: none.
    report_obstacles: ''
    # Sign the model file with HMAC-SHA256 using this key file (at least 16 bytes); a generator with require_signature_key_file runs only models signed with it. Empty: unsigned.
    signing_key_file: ''
