<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>valvetrain_twin</name>
  <version>0.1.0</version>
  <description>Digital twin of a DMU diesel-engine valvetrain test bench: cam motion laws, reduced,
    2-DOF and OHC multibody valvetrain dynamics, a mock crank encoder, simulation and monitor nodes,
    rosbag2 recording and Rerun views.</description>
  <maintainer email="valvetrain-twin@example.org">valvetrain_twin developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- rosdep key of rosdistro's python.yaml that installs rosbags by pip -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- no rosdep key in rosdistro's python.yaml (checked against ros/rosdistro rosdep/python.yaml): install
       them by pip with the tested pins, `pip install -c constraints.txt mcap rerun-sdk asammdf npTDMS dask
       distributed xarray zarr optuna` (docs/usage.md, "The ROS way"):
       mcap (reading MCAP bags record by record: recovery, chunk CRCs);
       rerun-sdk (Rerun views), asammdf (MDF4 bench files), npTDMS (TDMS bench files);
       dask, distributed, xarray, zarr, optuna (design studies) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- the benchmarks and two tests measure node processes with psutil; the twin itself does not use it -->
  <test_depend>python3-psutil</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
