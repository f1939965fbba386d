<!-- A small kinematic tree for tests/test_tree.py: a torso hinge shared by two arms, a
     slide on one arm, a nonzero ref, a site end effector, and a joint coupled to another
     by a linear polynomial (q_f - qpos0_f = 0.1 + 0.5 (q_l - qpos0_l)). Degrees. -->
<mujoco model="tree">
  <worldbody>
    <body name="torso" pos="0 0 0.5" euler="0 0 15">
      <joint name="waist" type="hinge" axis="0 0 1" range="-90 90"/>
      <geom type="sphere" size="0.05" mass="1"/>
      <body name="l_upper" pos="0 0.2 0.1" euler="10 0 0">
        <joint name="l_shoulder" type="hinge" axis="0 1 0" pos="0 0 0.02" range="-120 120"/>
        <geom type="sphere" size="0.05" mass="1"/>
        <body name="l_lower" pos="0.3 0 0">
          <joint name="l_slide" type="slide" axis="1 0 0" range="-0.1 0.1"/>
          <geom type="sphere" size="0.05" mass="1"/>
          <body name="l_hand" pos="0.25 0 0" euler="0 30 0">
            <joint name="l_wrist" type="hinge" axis="1 1 0" ref="20" range="-90 90"/>
            <geom type="sphere" size="0.05" mass="1"/>
            <site name="l_tool" pos="0.1 0 0.02" euler="5 10 -15"/>
          </body>
        </body>
      </body>
      <body name="r_upper" pos="0 -0.2 0.1" euler="-10 0 0">
        <joint name="r_shoulder" type="hinge" axis="0 1 0" range="-120 120"/>
        <geom type="sphere" size="0.05" mass="1"/>
        <body name="r_lower" pos="0.3 0 0">
          <joint name="r_elbow" type="hinge" axis="0 0 1" ref="-10" range="-120 120"/>
          <geom type="sphere" size="0.05" mass="1"/>
          <body name="r_hand" pos="0.25 0 0">
            <joint name="r_wrist" type="hinge" axis="0 1 0" range="-90 90"/>
            <geom type="sphere" size="0.05" mass="1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="r_wrist" joint2="r_elbow" polycoef="0.1 0.5 0 0 0"/>
  </equality>
</mujoco>
