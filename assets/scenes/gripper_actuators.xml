<!-- Finger position actuators (pick-and-place only; push and reach keep the gripper blocked), as in gymnasium-robotics. -->
<actuator>
  <position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:l_gripper_finger_joint" kp="30000" name="robot0:l_gripper_finger_joint" user="1"/>
  <position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:r_gripper_finger_joint" kp="30000" name="robot0:r_gripper_finger_joint" user="1"/>
</actuator>
