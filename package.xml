<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>stable_vf_ros</name>
  <version>0.1.0</version>
  <description>
    Learn a motion from a few demonstrations as a provably stable vector field (extreme learning
    machine + fitted quadratic Lyapunov candidate + constrained quadratic program, after Lemme et
    al., Neurocomputing 2014) and execute it safely: a trainer that reads rosbag2/MCAP recordings
    and writes a certified model, and a generator that streams velocity or pose targets and stops
    when the state leaves the certified workspace.
  </description>
  <maintainer email="maintainers@stable-vf-ros.invalid">stable_vf_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- the ~/execute action; stable_vf_ros_interfaces/ in this repository (README, "With a ROS 2 install") -->
  <exec_depend>stable_vf_ros_interfaces</exec_depend>
  <!-- the end-effector pose from /tf and /tf_static -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- for launch/train_and_run.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- daqp, osqp, mcap, mcap-ros2-support and mujoco have no rosdep key: see README, "With a ROS 2 install". -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
