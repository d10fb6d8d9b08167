<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>washout_ros</name>
  <version>0.1.0</version>
  <description>
    Classical washout motion cueing for 6-DOF Stewart-platform simulators, with the optimal
    washout position for single and multi-occupant cabins (PSO and adaptive chaos PSO).
  </description>
  <maintainer email="washout-ros@example.com">washout_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- mcap (the MCAP reader/writer of the bag tools) and osqp (the QP solver of the model
       predictive cueing) have no rosdep key: rosdistro defines neither python3-mcap nor
       python3-osqp nor a pip key for them (checked in test/test_package.py). A ROS user
       installs them with pip: see the README, "In a ROS 2 workspace". -->
  <!-- for launch/washout.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ament_flake8</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
