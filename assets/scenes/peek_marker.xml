<!-- peek_push's marker (robo_asym/envs/tasks.py, PeekSpec): a mocap body the env places on the table top
     each episode, so it moves with no physics. A flat plate, and a flag at each of its +y and -y ends that
     the env shows (alpha 1) only while the gripper is above the plate, and only the flag on the side of the
     pad that counts. Visual only: nothing here collides, so the block slides over it. No material: the
     randomisation groups recolour named materials, and the flags must stay readable under every split. -->
<body name="peek_marker" mocap="true" pos="1.36 0.91 0.4">
  <geom name="peek_marker" type="box" size="0.035 0.035 0.0015" pos="0 0 0.0015" rgba="0.95 0.85 0.1 1" contype="0" conaffinity="0"/>
  <geom name="peek_flag_plus" type="box" size="0.018 0.018 0.03" pos="0 0.05 0.03" rgba="0.1 0.9 0.2 0" contype="0" conaffinity="0"/>
  <geom name="peek_flag_minus" type="box" size="0.018 0.018 0.03" pos="0 -0.05 0.03" rgba="0.1 0.9 0.2 0" contype="0" conaffinity="0"/>
</body>
