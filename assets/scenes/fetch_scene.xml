<!--
  robo_asym's Fetch scene. The robot body tree (robot.xml) and its meshes come from
  gymnasium-robotics (so kinematics, control and task semantics match published HER results);
  everything around it is ours: table, object, floor, lights, the actor's cameras and one
  texture slot per randomisable surface. The builder fills in {FETCH_DIR} (gymnasium-robotics'
  fetch asset folder), {OBJECT} (the object body, or nothing for reach) and {DISTRACTORS} (the parked
  distractor slots, distractor_slot.xml once per slot).
  No goal marker is drawn: the goal reaches the actor as a vector.
-->
<mujoco model="robo_asym_fetch">
  <compiler angle="radian" coordinate="local" meshdir="{FETCH_DIR}/../stls/fetch"/>
  <option timestep="0.002">
    <flag warmstart="enable"/>
  </option>
  <visual>
    <headlight ambient="0.1 0.1 0.1" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="1024" offheight="1024"/>
  </visual>

  <asset>
    <!-- Randomisable texture slots: pixels are rewritten in place (same size, same address). -->
    <texture name="tex_skybox" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.65" rgb2="0.2 0.22 0.25" width="32" height="32"/>
    <texture name="tex_floor" type="2d" builtin="checker" rgb1="0.25 0.25 0.27" rgb2="0.2 0.2 0.22" width="64" height="64"/>
    <texture name="tex_table" type="2d" builtin="flat" rgb1="0.75 0.72 0.68" width="64" height="64"/>
    <texture name="tex_object" type="2d" builtin="flat" rgb1="0.85 0.2 0.15" width="64" height="64"/>
    <texture name="tex_robot_arm" type="2d" builtin="flat" rgb1="0.9 0.9 0.9" width="64" height="64"/>
    <texture name="tex_robot_body" type="2d" builtin="flat" rgb1="0.9 0.9 0.9" width="64" height="64"/>

    <material name="floor_mat" texture="tex_floor" texrepeat="4 4" specular="0" shininess="0.1" reflectance="0" rgba="1 1 1 1"/>
    <material name="table_mat" texture="tex_table" texrepeat="2 2" specular="0.1" shininess="0.3" reflectance="0" rgba="1 1 1 1"/>
    <material name="block_mat" texture="tex_object" specular="0.1" shininess="0.3" reflectance="0" rgba="1 1 1 1"/>
    <material name="robot0:geomMat" texture="tex_robot_arm" shininess="0.03" specular="0.4"/>
    <material name="robot0:gripper_finger_mat" texture="tex_robot_arm" shininess="0.03" specular="0.4" reflectance="0"/>
    <material name="robot0:gripper_mat" texture="tex_robot_arm" shininess="0.03" specular="0.4" reflectance="0"/>
    <material name="robot0:arm_mat" texture="tex_robot_arm" shininess="0.03" specular="0.4" reflectance="0"/>
    <material name="robot0:head_mat" texture="tex_robot_body" shininess="0.03" specular="0.4" reflectance="0"/>
    <material name="robot0:torso_mat" texture="tex_robot_body" shininess="0.03" specular="0.4" reflectance="0"/>
    <material name="robot0:base_mat" texture="tex_robot_body" shininess="0.03" specular="0.4" reflectance="0"/>

    <mesh file="base_link_collision.stl" name="robot0:base_link"/>
    <mesh file="bellows_link_collision.stl" name="robot0:bellows_link"/>
    <mesh file="elbow_flex_link_collision.stl" name="robot0:elbow_flex_link"/>
    <mesh file="estop_link.stl" name="robot0:estop_link"/>
    <mesh file="forearm_roll_link_collision.stl" name="robot0:forearm_roll_link"/>
    <mesh file="gripper_link.stl" name="robot0:gripper_link"/>
    <mesh file="head_pan_link_collision.stl" name="robot0:head_pan_link"/>
    <mesh file="head_tilt_link_collision.stl" name="robot0:head_tilt_link"/>
    <mesh file="l_wheel_link_collision.stl" name="robot0:l_wheel_link"/>
    <mesh file="laser_link.stl" name="robot0:laser_link"/>
    <mesh file="r_wheel_link_collision.stl" name="robot0:r_wheel_link"/>
    <mesh file="torso_lift_link_collision.stl" name="robot0:torso_lift_link"/>
    <mesh file="shoulder_pan_link_collision.stl" name="robot0:shoulder_pan_link"/>
    <mesh file="shoulder_lift_link_collision.stl" name="robot0:shoulder_lift_link"/>
    <mesh file="upperarm_roll_link_collision.stl" name="robot0:upperarm_roll_link"/>
    <mesh file="wrist_flex_link_collision.stl" name="robot0:wrist_flex_link"/>
    <mesh file="wrist_roll_link_collision.stl" name="robot0:wrist_roll_link"/>
    <mesh file="torso_fixed_link.stl" name="robot0:torso_fixed_link"/>
  </asset>

  <!-- Same mocap weld, contact exclusions and defaults as gymnasium-robotics' Fetch. -->
  <equality>
    <weld body1="robot0:mocap" body2="robot0:gripper_link" solimp="0.9 0.95 0.001" solref="0.02 1"/>
  </equality>
  <contact>
    <exclude body1="robot0:r_gripper_finger_link" body2="robot0:l_gripper_finger_link"/>
    <exclude body1="robot0:torso_lift_link" body2="robot0:torso_fixed_link"/>
    <exclude body1="robot0:torso_lift_link" body2="robot0:shoulder_pan_link"/>
  </contact>
  <default>
    <default class="robot0:fetch">
      <geom margin="0.001" material="robot0:geomMat" rgba="1 1 1 1" solimp="0.99 0.99 0.01" solref="0.01 1" type="mesh" user="0"/>
      <joint armature="1" damping="50" frictionloss="0" stiffness="0"/>
      <default class="robot0:fetchGripper">
        <geom condim="4" margin="0.001" type="box" user="0" rgba="0.356 0.361 0.376 1.0"/>
        <joint armature="100" damping="1000" limited="true" solimplimit="0.99 0.999 0.01" solreflimit="0.01 1" type="slide"/>
      </default>
      <default class="robot0:grey">
        <geom rgba="0.356 0.361 0.376 1.0"/>
      </default>
      <default class="robot0:blue">
        <geom rgba="0.086 0.506 0.767 1.0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <geom name="floor0" pos="0.8 0.75 0" size="1.6 1.4 1" type="plane" condim="3" material="floor_mat"/>
    <include file="{FETCH_DIR}/robot.xml"/>
    <body pos="1.3 0.75 0.2" name="table0">
      <geom name="table0" size="0.25 0.35 0.2" type="box" mass="2000" material="table_mat"/>
    </body>
    {OBJECT}
    <light name="light_key" directional="false" pos="1.6 0.2 2.2" dir="-0.2 0.3 -1" diffuse="0.7 0.7 0.7" ambient="0.15 0.15 0.15" specular="0.3 0.3 0.3" castshadow="false" attenuation="1 0 0"/>
    <light name="light_fill" directional="false" pos="1.2 1.4 1.8" dir="0 -0.4 -1" diffuse="0.35 0.35 0.35" ambient="0.05 0.05 0.05" specular="0.1 0.1 0.1" castshadow="false" attenuation="1 0 0"/>
    <light name="light_top" directional="true" pos="1.3 0.75 3.0" dir="0 0 -1" diffuse="0.25 0.25 0.25" ambient="0.05 0.05 0.05" specular="0.1 0.1 0.1" castshadow="false"/>
    <!-- The actor's fixed third-person camera, facing the robot across the table. -->
    <camera name="front" pos="1.8 0.75 1.2" xyaxes="0 1 0 -0.842 0 0.540" fovy="45"/>
    <!-- A second fixed view from the robot's left. -->
    <camera name="side" pos="1.3 -0.05 1.05" xyaxes="1 0 0 0 0.6 0.8" fovy="55"/>
  </worldbody>
  {DISTRACTORS}
  {ACTUATORS}
</mujoco>
