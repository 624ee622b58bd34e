<?xml version="1.0" ?>
<robot name="hector" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="package://example-robot-data/robots/hector_description/urdf/quadrotor_base.urdf.xacro"/>
  <xacro:quadrotor_base_macro/>
</robot>
