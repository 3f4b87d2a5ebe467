<!-- The manipulated object: a 5 cm block on a free joint (as in gymnasium-robotics' Fetch push / pick-and-place). -->
<body name="object0" pos="0.025 0.025 0.025">
  <joint name="object0:joint" type="free" damping="0.01"/>
  <geom size="0.025 0.025 0.025" type="box" condim="3" name="object0" material="block_mat" mass="2"/>
  <site name="object0" pos="0 0 0" size="0.02 0.02 0.02" rgba="0 0 0 0" type="sphere"/>
</body>
