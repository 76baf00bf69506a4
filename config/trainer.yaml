# Parameters of the trainer node, every one with its default (test/test_trainer_node.py checks
# this file against stable_vf_ros/pipeline.py). Use:
#   ros2 run stable_vf_ros trainer --ros-args --params-file trainer.yaml \
#     -p "bags:=[/path/to/bag]" -p output:=/path/to/model.json
# Quote strings in lists: a bare y is a boolean in ROS YAML (axes: ['x', 'y']).
stable_vf_trainer:
  ros__parameters:
    # --- Recordings
    # Recordings to learn from: rosbag2 directories, .mcap / .db3 files or ROS 1 .bag files
    # (string list).
    bags: []
    # Pose topic (PoseStamped, PoseWithCovarianceStamped, TransformStamped, Odometry); empty: the
    # only pose-like topic, unless tf_parent/tf_child are set.
    topic: ''
    # TF parent frame: learn the pose of tf_child in this frame.
    tf_parent: ''
    # TF child frame (the end effector) when reading /tf.
    tf_child: ''
    # Position axes the model uses, in order: 2 or 3 of x, y, z, as a list (quote them: ['x',
    # 'y']; a bare y is a boolean in ROS YAML) or a string such as xy.
    axes: ['x', 'y', 'z']
    # Frame the recordings must be in (empty: take it from the recordings, which must agree).
    frame_id: ''
    # Rate (Hz) the poses were taken at, for recordings without usable time stamps (e.g. zero
    # stamps written by a script): pose #i gets the time i / sample_rate (0: use the recorded
    # stamps).
    sample_rate: 0.0
    # --- Segmentation into demonstrations (see stable_vf_ros/demonstrations.py)
    # A time gap between poses longer than this (s) separates demonstrations.
    split_gap: 0.5
    # Speed (m/s) below which the end effector is at rest.
    pause_speed: 0.01
    # A rest at least this long (s) separates demonstrations; rest at the start and end of each
    # one is trimmed.
    pause_duration: 0.5
    # Explicit demonstrations as [start, end, start, end, ...] in seconds from each recording's
    # first pose (empty: split by gaps and pauses).
    time_windows: []
    # Demonstrations shorter than this (s) are dropped.
    min_duration: 0.2
    # --- Differentiation
    # Rate (Hz) of the uniform grid demonstrations are resampled to (0: recorded rate).
    resample_rate: 0.0
    # Savitzky-Golay differentiation window (s).
    savgol_window: 0.1
    # Savitzky-Golay polynomial order.
    savgol_order: 2
    # --- Goal
    # Largest allowed distance (m) of a demonstration end point from the mean goal.
    goal_tolerance: 0.01
    # Translate demonstrations to end at the mean goal instead of failing when they end further
    # apart than goal_tolerance.
    align_goals: false
    # --- Learner (stable_vf_ros.fit)
    # Hidden neurons R of the network.
    hidden_neurons: 100
    # Ridge regularisation epsilon of the readout.
    regularization: 1.0
    # Candidate constraint samples N_C drawn in the workspace per iteration.
    samples_per_iteration: 1000
    # Cap on constraint-sampling iterations before training fails.
    max_iterations: 100
    # Workspace = bounding box of data and goal grown by this fraction of its largest side on
    # every side.
    workspace_margin: 0.1
    # Scale of the random input weights and biases (inputs normalised to the workspace).
    input_gain: 6.0
    # Seed of the network weights and of constraint sampling.
    seed: 0
    # Prove stability on the whole workspace; if the proof fails nothing is written. false: skip
    # it and write an uncertified model.
    certify: true
    # --- Outputs
    # Model file to write (JSON); required.
    output: ''
    # Replace an existing model file and report.
    overwrite: false
    # Directory for <model>_report.yaml and .png (empty: next to the model).
    report_dir: ''
    # Draw the PNG report (false saves about a second).
    plot: true
