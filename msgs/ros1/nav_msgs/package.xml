<?xml version="1.0"?>
<!-- Written for reemc-walk: Debian's ros-nav-msgs 1.13.1 ships the .msg files without a package.xml;
     roslibrust's code generator needs one to recognise the package. -->
<package format="2">
  <name>nav_msgs</name>
  <version>1.13.1</version>
  <description>ROS 1 nav_msgs message definitions (copied from Debian's ros-nav-msgs)</description>
  <maintainer email="none@example.invalid">unmaintained copy</maintainer>
  <license>BSD</license>
</package>
