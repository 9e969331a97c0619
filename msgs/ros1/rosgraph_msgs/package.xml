<?xml version="1.0"?>
<!-- Written for reemc-walk: Debian's ros-rosgraph-msgs 1.11.3 ships the .msg files without a package.xml;
     roslibrust's code generator needs one to recognise the package. -->
<package format="2">
  <name>rosgraph_msgs</name>
  <version>1.11.3</version>
  <description>ROS 1 rosgraph_msgs message definitions (copied from Debian's ros-rosgraph-msgs)</description>
  <maintainer email="none@example.invalid">unmaintained copy</maintainer>
  <license>BSD</license>
</package>
