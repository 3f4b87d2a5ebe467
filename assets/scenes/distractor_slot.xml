<!-- One pre-allocated distractor slot ({I} is its index), appended after the worldbody by the builder.
     Parked (the canonical state): hidden in geom group 3, colliding with nothing, gravity-compensated so it
     floats still, inside the table. The distractors group turns a slot into a free box, cylinder or sphere
     on the table top (shape, size, mass, texture) and parks it again on restore. -->
<asset>
  <texture name="tex_distractor{I}" type="2d" builtin="flat" rgb1="0.5 0.5 0.5" width="32" height="32"/>
  <material name="distractor{I}_mat" texture="tex_distractor{I}" specular="0.1" shininess="0.3" reflectance="0" rgba="1 1 1 1"/>
</asset>
<worldbody>
  <body name="distractor{I}" pos="1.3 0.75 0.2" gravcomp="1">
    <joint name="distractor{I}:joint" type="free" damping="0.01"/>
    <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
    <geom name="distractor{I}" type="box" size="0.02 0.02 0.02" condim="3" contype="0" conaffinity="0" group="3" material="distractor{I}_mat"/>
  </body>
</worldbody>
