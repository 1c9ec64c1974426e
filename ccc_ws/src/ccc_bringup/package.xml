<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ccc_bringup</name>
  <version>0.2.0</version>
  <description>Bring-up of the ccc suite: the launch file, the suite definition, the pip-only launcher, the experiment of the paper through the nodes, and the tests that start several nodes.</description>
  <maintainer email="ccc@example.org">ccc developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>ccc_common</exec_depend>
  <exec_depend>ccc_paths</exec_depend>
  <exec_depend>ccc_controller</exec_depend>
  <exec_depend>ccc_stage_driver</exec_depend>
  <exec_depend>ccc_tools</exec_depend>
  <exec_depend>ccc_commission</exec_depend>
  <exec_depend>ccc_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ccc_sim</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <test_depend>std_srvs</test_depend>
  <test_depend>nav_msgs</test_depend>
  <test_depend>trajectory_msgs</test_depend>
  <test_depend>lifecycle_msgs</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>python3-numpy</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
