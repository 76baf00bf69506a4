<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>stable_vf_ros_interfaces</name>
  <version>0.1.0</version>
  <description>
    Interface definitions of stable_vf_ros: the Execute action (run the learned stable vector
    field towards its goal, with the Lyapunov value and the distance to the goal as feedback and
    reached or the stop reason as the result).
  </description>
  <maintainer email="maintainers@stable-vf-ros.invalid">stable_vf_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>action_msgs</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
