<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sma_nodes</name>
  <version>0.1.0</version>
  <description>
    A virtual actuator rig for a shape-memory-alloy (NiTi) wire under constant load: plant, PID
    controller, reference generator, gain optimiser, recorder and replay as rclpy nodes on
    std_msgs topics, after R. C. C. Chau, Controller Gain Optimization for Position Control of an
    SMA Wire (University of Waterloo, 2007).
  </description>
  <maintainer email="sma-nodes@example.invalid">sma_nodes developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
