<?xml version="1.0"?>
<package format="3">
  <name>cograph_msgs</name>
  <version>0.1.0</version>
  <description>Messages of cograph's robot side: the per-instance features that go with an FO image.</description>
  <maintainer email="cograph@example.invalid">cograph</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
