<!-- REEM-C lower body for MuJoCo / MJX: floating base_link with the upper body lumped into it,
     two 6-DoF position-controlled legs, with collision primitives for the legs: the feet and shanks
     collide with the other leg, knees, thighs, base and torso with the floor (issue 33; v1 and v2
     were trained on reemc_feet_only.xml, this file without them). Built from the public facts in
     shared/reference/reemc_facts.md (URDF kinematics of pal-robotics/reemc_robot 1.0.20; link masses,
     COMs and the lumped upper body of pal_mjlab's reemc_velocity model, 81.2 kg in total).
     No meshes: every geom is a primitive. This file is the single source of truth for joint names,
     order (actuator order = policy order), limits, gains and the default pose (keyframe "stand").
     Frames follow the URDF: every leg joint turns about its local z axis. -->
<mujoco model="reemc">
  <compiler angle="radian" autolimits="true"/>
  <!-- 5 ms implicitfast steps, 4 per 20 ms control period. Newton with few iterations and
       explicit foot-floor contact pairs keep MJX's static constraint sizes small (the MJX tuning
       guide); implicitfast integrates the servo damping implicitly, so stiff gains stay stable. -->
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="4" ls_iterations="6" cone="pyramidal"/>
  <size nkey="1"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="leg">
      <!-- armature: reflected rotor inertia, about 1e-5 kg m^2 x reduction^2 (~100) -->
      <joint type="hinge" axis="0 0 1" armature="0.2" damping="1.0" limited="true"/>
    </default>
    <default class="visual">
      <geom group="1" rgba="0.75 0.75 0.78 1" density="0"/>
    </default>
    <default class="foot">
      <geom type="box" group="2" rgba="0.2 0.2 0.25 1" density="0"/>
    </default>
    <!-- collision primitives for explicit pairs only (contype/conaffinity stay 0): capsules for the
         limbs, as wide sideways as the URDF's thigh and shank boxes (0.15 m, inner face 0.015 m
         from the leg's centre line at q=0; reemc_facts.md §3), boxes for the trunk -->
    <default class="collide">
      <geom group="3" rgba="0.8 0.3 0.3 0.4" density="0"/>
    </default>
  </default>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.7 0.8" rgb2="0.1 0.1 0.15" width="256" height="256"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <body name="base_link" pos="0 0 0.8">
      <camera name="track" mode="trackcom" pos="0.4 -3.0 0.2" xyaxes="1 0 0 0 0.05 1"/>
      <freejoint name="root"/>
      <!-- base_link + torso, arms (walking rest pose), head and hands as one rigid body -->
      <inertial pos="-0.004467 -7e-05 0.148496" mass="55.995912" fullinertia="4.13886 2.300711 2.239047 -9.8e-05 0.269555 -0.005964"/>
      <geom class="visual" type="box" pos="-0.022 0 0.01" size="0.15 0.175 0.07"/>
      <geom class="visual" type="box" pos="-0.02 0 0.36" size="0.13 0.19 0.2"/>
      <geom name="base" class="collide" type="box" pos="-0.022 0 0.01" size="0.15 0.175 0.07"/>
      <geom name="torso" class="collide" type="box" pos="-0.02 0 0.36" size="0.13 0.19 0.2"/>
      <geom class="visual" type="sphere" pos="0 0 0.68" size="0.11"/>
      <geom class="visual" type="capsule" fromto="0 0.25 0.5 0.05 0.27 0.2" size="0.045"/>
      <geom class="visual" type="capsule" fromto="0 -0.25 0.5 0.05 -0.27 0.2" size="0.045"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <!-- approximate head centre: the top of the head is 0.78 m above base_link -->
      <site name="head" pos="0 0 0.68" size="0.01"/>
      <body name="leg_left_1_link" pos="0 0.075 -0.14353" euler="0 0 0">
        <inertial pos="-0.02571 0 0.02557" mass="1.02901" fullinertia="0.001321877 0.00185286 0.000842314 -1.5e-08 0.000400223 -5.06e-07"/>
        <joint name="leg_left_1_joint" class="leg" range="-0.785398 0.523599"/>
        <body name="leg_left_2_link" pos="0 0 0" euler="0 1.57079633 0">
          <inertial pos="0.00057 0.00881 -0.01125" mass="0.69621" fullinertia="0.000841647 0.000397949 0.000841967 2.687e-06 6.672e-06 -2.669e-05"/>
          <joint name="leg_left_2_joint" class="leg" range="-0.261799 0.523599"/>
          <body name="leg_left_3_link" pos="0 0 0" euler="-1.57079633 0 0">
            <inertial pos="0.1521 -0.0094 0.0152" mass="4.82" fullinertia="0.005078852 0.028501002 0.026323876 -0.000340797 0.002259544 -3.0478e-05"/>
            <joint name="leg_left_3_joint" class="leg" range="-1.745329 0.785398"/>
            <geom class="visual" type="capsule" fromto="0.03 0 0 0.27 0 0" size="0.055"/>
            <geom name="left_thigh" class="collide" type="capsule" fromto="0.06 0 0 0.24 0 0" size="0.06"/>
            <body name="leg_left_4_link" pos="0.3 0 0" euler="0 0 0">
              <inertial pos="0.1368 0.0099 0.0173" mass="3.35" fullinertia="0.003610064 0.024706498 0.022723219 0.00012221 -0.001602099 -8.1295e-05"/>
              <joint name="leg_left_4_joint" class="leg" range="0.0 2.617994"/>
              <geom class="visual" type="capsule" fromto="0.03 0 0 0.27 0 0" size="0.055"/>
              <geom name="left_knee" class="collide" type="sphere" pos="0 0 0" size="0.06"/>
              <geom name="left_shank" class="collide" type="capsule" fromto="0.06 0 0 0.24 0 0" size="0.055"/>
              <body name="leg_left_5_link" pos="0.3 0 0" euler="0 0 0">
                <inertial pos="-0.00028 0.01119 0.00859" mass="0.68213" fullinertia="0.00082035 0.000820741 0.00037614 4.85e-07 -2.263e-06 2.8922e-05"/>
                <joint name="leg_left_5_joint" class="leg" range="-1.308997 0.785398"/>
                <body name="leg_left_6_link" pos="0 0 0" euler="1.57079633 0 0">
                  <inertial pos="0.061129 0.003362 -0.004923" mass="2.01043" fullinertia="0.003714864 0.005378768 0.003572908 -0.000210011 0.001116123 -0.000124207"/>
                  <joint name="leg_left_6_joint" class="leg" range="-0.523599 0.261799"/>
                  <geom class="visual" type="box" pos="0.06 0 0.02" size="0.05 0.05 0.05"/>
                  <body name="left_sole_link" pos="0.117 0 0" euler="0 -1.5707963267948966 0">
                    <inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>
                    <geom name="left_foot" class="foot" pos="0.0195 0.010 0.015" size="0.105 0.07 0.015"/>
                    <site name="left_sole" pos="0 0 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="leg_right_1_link" pos="0 -0.075 -0.14353" euler="0 0 0">
        <inertial pos="-0.02571 0 0.02557" mass="1.02901" fullinertia="0.001321877 0.00185286 0.000842314 1.5e-08 0.000400223 5.06e-07"/>
        <joint name="leg_right_1_joint" class="leg" range="-0.523599 0.785398"/>
        <body name="leg_right_2_link" pos="0 0 0" euler="0 1.57079633 0">
          <inertial pos="0.00057 -0.00881 -0.01125" mass="0.69621" fullinertia="0.000841647 0.000397949 0.000841967 -2.687e-06 6.672e-06 2.669e-05"/>
          <joint name="leg_right_2_joint" class="leg" range="-0.523599 0.261799"/>
          <body name="leg_right_3_link" pos="0 0 0" euler="-1.57079633 0 0">
            <inertial pos="0.1521 -0.0094 -0.0152" mass="4.82" fullinertia="0.005078852 0.028501002 0.026323876 -0.000340797 -0.002259544 3.0478e-05"/>
            <joint name="leg_right_3_joint" class="leg" range="-1.745329 0.785398"/>
            <geom class="visual" type="capsule" fromto="0.03 0 0 0.27 0 0" size="0.055"/>
            <geom name="right_thigh" class="collide" type="capsule" fromto="0.06 0 0 0.24 0 0" size="0.06"/>
            <body name="leg_right_4_link" pos="0.3 0 0" euler="0 0 0">
              <inertial pos="0.1368 0.0099 -0.0173" mass="3.35" fullinertia="0.003610064 0.024706498 0.022723219 0.00012221 0.001602099 8.1295e-05"/>
              <joint name="leg_right_4_joint" class="leg" range="0.0 2.617994"/>
              <geom class="visual" type="capsule" fromto="0.03 0 0 0.27 0 0" size="0.055"/>
              <geom name="right_knee" class="collide" type="sphere" pos="0 0 0" size="0.06"/>
              <geom name="right_shank" class="collide" type="capsule" fromto="0.06 0 0 0.24 0 0" size="0.055"/>
              <body name="leg_right_5_link" pos="0.3 0 0" euler="0 0 0">
                <inertial pos="-0.00028 0.01119 -0.00859" mass="0.68213" fullinertia="0.00082035 0.000820741 0.00037614 4.85e-07 2.263e-06 -2.8922e-05"/>
                <joint name="leg_right_5_joint" class="leg" range="-1.308997 0.785398"/>
                <body name="leg_right_6_link" pos="0 0 0" euler="1.57079633 0 0">
                  <inertial pos="0.061129 -0.003362 -0.004923" mass="2.01043" fullinertia="0.003714864 0.005378768 0.003572908 0.000210011 0.001116123 0.000124207"/>
                  <joint name="leg_right_6_joint" class="leg" range="-0.261799 0.523599"/>
                  <geom class="visual" type="box" pos="0.06 0 0.02" size="0.05 0.05 0.05"/>
                  <body name="right_sole_link" pos="0.117 0 0" euler="0 -1.5707963267948966 0">
                    <inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>
                    <geom name="right_foot" class="foot" pos="0.0195 -0.010 0.015" size="0.105 0.07 0.015"/>
                    <site name="right_sole" pos="0 0 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair name="left_foot_floor" geom1="left_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="right_foot_floor" geom1="right_foot" geom2="floor" condim="3" friction="1 1"/>
    <!-- a fall lands on the floor -->
    <pair name="left_knee_floor" geom1="left_knee" geom2="floor" condim="3" friction="1 1"/>
    <pair name="right_knee_floor" geom1="right_knee" geom2="floor" condim="3" friction="1 1"/>
    <pair name="left_thigh_floor" geom1="left_thigh" geom2="floor" condim="3" friction="1 1"/>
    <pair name="right_thigh_floor" geom1="right_thigh" geom2="floor" condim="3" friction="1 1"/>
    <pair name="base_floor" geom1="base" geom2="floor" condim="3" friction="1 1"/>
    <pair name="torso_floor" geom1="torso" geom2="floor" condim="3" friction="1 1"/>
    <!-- left-right: frictionless (condim 1), what matters is that legs cannot pass through each
         other; every pair named self_* is a left-right leg contact (the evaluator and training
         count them by that prefix) -->
    <pair name="self_foot_foot" geom1="left_foot" geom2="right_foot" condim="1"/>
    <pair name="self_lfoot_rshank" geom1="left_foot" geom2="right_shank" condim="1"/>
    <pair name="self_rfoot_lshank" geom1="right_foot" geom2="left_shank" condim="1"/>
    <pair name="self_shank_shank" geom1="left_shank" geom2="right_shank" condim="1"/>
    <pair name="self_knee_knee" geom1="left_knee" geom2="right_knee" condim="1"/>
    <pair name="self_thigh_thigh" geom1="left_thigh" geom2="right_thigh" condim="1"/>
  </contact>
  <actuator>
    <position name="leg_left_1_joint" joint="leg_left_1_joint" kp="600" kv="20" ctrlrange="-0.785398 0.523599" forcerange="-127 127"/>
    <position name="leg_left_2_joint" joint="leg_left_2_joint" kp="1000" kv="25" ctrlrange="-0.261799 0.523599" forcerange="-76 76"/>
    <position name="leg_left_3_joint" joint="leg_left_3_joint" kp="1000" kv="25" ctrlrange="-1.745329 0.785398" forcerange="-127 127"/>
    <position name="leg_left_4_joint" joint="leg_left_4_joint" kp="1200" kv="30" ctrlrange="0.0 2.617994" forcerange="-284 284"/>
    <position name="leg_left_5_joint" joint="leg_left_5_joint" kp="800" kv="20" ctrlrange="-1.308997 0.785398" forcerange="-147 147"/>
    <position name="leg_left_6_joint" joint="leg_left_6_joint" kp="600" kv="15" ctrlrange="-0.523599 0.261799" forcerange="-76 76"/>
    <position name="leg_right_1_joint" joint="leg_right_1_joint" kp="600" kv="20" ctrlrange="-0.523599 0.785398" forcerange="-127 127"/>
    <position name="leg_right_2_joint" joint="leg_right_2_joint" kp="1000" kv="25" ctrlrange="-0.523599 0.261799" forcerange="-76 76"/>
    <position name="leg_right_3_joint" joint="leg_right_3_joint" kp="1000" kv="25" ctrlrange="-1.745329 0.785398" forcerange="-127 127"/>
    <position name="leg_right_4_joint" joint="leg_right_4_joint" kp="1200" kv="30" ctrlrange="0.0 2.617994" forcerange="-284 284"/>
    <position name="leg_right_5_joint" joint="leg_right_5_joint" kp="800" kv="20" ctrlrange="-1.308997 0.785398" forcerange="-147 147"/>
    <position name="leg_right_6_joint" joint="leg_right_6_joint" kp="600" kv="15" ctrlrange="-0.261799 0.523599" forcerange="-76 76"/>
  </actuator>
  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <velocimeter name="imu_linvel" site="imu"/>
    <force name="left_foot_force" site="left_sole"/>
    <torque name="left_foot_torque" site="left_sole"/>
    <force name="right_foot_force" site="right_sole"/>
    <torque name="right_foot_torque" site="right_sole"/>
    <framelinvel name="left_foot_linvel" objtype="site" objname="left_sole"/>
    <framelinvel name="right_foot_linvel" objtype="site" objname="right_sole"/>
    <framepos name="left_foot_pos" objtype="site" objname="left_sole"/>
    <framepos name="right_foot_pos" objtype="site" objname="right_sole"/>
    <framepos name="head_pos" objtype="site" objname="head"/>
    <!-- left-right leg contacts found this step, one sensor per self_* pair (training's
         `self_contact` reads their sum) -->
    <contact name="self_foot_foot" geom1="left_foot" geom2="right_foot" data="found" num="1"/>
    <contact name="self_lfoot_rshank" geom1="left_foot" geom2="right_shank" data="found" num="1"/>
    <contact name="self_rfoot_lshank" geom1="right_foot" geom2="left_shank" data="found" num="1"/>
    <contact name="self_shank_shank" geom1="left_shank" geom2="right_shank" data="found" num="1"/>
    <contact name="self_knee_knee" geom1="left_knee" geom2="right_knee" data="found" num="1"/>
    <contact name="self_thigh_thigh" geom1="left_thigh" geom2="right_thigh" data="found" num="1"/>
    <actuatorfrc name="leg_left_1_joint_torque" actuator="leg_left_1_joint"/>
    <actuatorfrc name="leg_left_2_joint_torque" actuator="leg_left_2_joint"/>
    <actuatorfrc name="leg_left_3_joint_torque" actuator="leg_left_3_joint"/>
    <actuatorfrc name="leg_left_4_joint_torque" actuator="leg_left_4_joint"/>
    <actuatorfrc name="leg_left_5_joint_torque" actuator="leg_left_5_joint"/>
    <actuatorfrc name="leg_left_6_joint_torque" actuator="leg_left_6_joint"/>
    <actuatorfrc name="leg_right_1_joint_torque" actuator="leg_right_1_joint"/>
    <actuatorfrc name="leg_right_2_joint_torque" actuator="leg_right_2_joint"/>
    <actuatorfrc name="leg_right_3_joint_torque" actuator="leg_right_3_joint"/>
    <actuatorfrc name="leg_right_4_joint_torque" actuator="leg_right_4_joint"/>
    <actuatorfrc name="leg_right_5_joint_torque" actuator="leg_right_5_joint"/>
    <actuatorfrc name="leg_right_6_joint_torque" actuator="leg_right_6_joint"/>
  </sensor>
  <keyframe>
    <!-- default standing pose: flat feet, base_link 0.80 m above the soles -->
    <key name="stand" qpos="0 0 0.8 1 0 0 0 0 0 -0.453049 0.906098 -0.453049 0 0 0 -0.453049 0.906098 -0.453049 0" ctrl="0 0 -0.453049 0.906098 -0.453049 0 0 0 -0.453049 0.906098 -0.453049 0"/>
  </keyframe>
</mujoco>
