<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <!-- CI/venv infrastructure only: ROS 2 Jazzy's tf2_msgs has no wheel, so .ci/bootstrap builds
       this message-only subset (TFMessage, the type of /tf and /tf_static) for the venv.
       A ROS install has the real tf2_msgs: never build or ship this one there. -->
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>TFMessage of ROS 2 Jazzy's tf2_msgs, for a ROS-less venv (stable_vf_ros CI).</description>
  <maintainer email="maintainers@stable-vf-ros.invalid">stable_vf_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
