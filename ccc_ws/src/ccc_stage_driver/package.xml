<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ccc_stage_driver</name>
  <version>0.2.0</version>
  <description>Stage driver node: sampling, amplifier commands through the safety guard, diagnostics, lockstep clock; backends behind one boundary (the simulated stage today).</description>
  <maintainer email="ccc@example.org">ccc developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>ccc_common</exec_depend>
  <exec_depend>ccc_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-grpcio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>ccc_controller</test_depend>
  <test_depend>ccc_paths</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
