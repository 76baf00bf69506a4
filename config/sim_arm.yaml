# Parameters of the simulated arm node, every one with its default:
#   ros2 run stable_vf_ros sim_arm --ros-args --params-file sim_arm.yaml
# Rendered from stable_vf_ros/sim/config.py (test/package/test_config_files.py).
stable_vf_sim_arm:
  ros__parameters:
    # Rate of joint_states and ee_pose, Hz. Allowed: 1 to 2000.
    rate_hz: 500.0
    # Physics step, s (the simulation keeps up with the wall clock). Allowed: 0.0001 to 0.01.
    timestep: 0.002
    # Without a new command for this long the arm is commanded to stop, s. Allowed: > 0.
    command_timeout: 0.1
    # Joint positions at start, rad (7 values, panda_joint1..7, within the Panda limits).
    initial_positions: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]
    # Frame of ee_pose and of accepted twists (the arm base).
    frame_id: 'base'
    # Damped least squares lambda for twist commands (m/s, rad/s). Allowed: >= 0.
    damping: 0.05
    # Null-space pull of twist commands towards initial_positions, 1/s (0: none). Allowed: >= 0.
    posture_gain: 0.5
    # Publish the links on /tf and /tf_static as robot_state_publisher would (frame_id -> link0 .. link7 -> ee).
    publish_tf: true
