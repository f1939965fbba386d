<!-- A small 5-joint arm written for jaxkin's tests: rotated bodies, tilted axes,
     joint anchors off the body origin, a nonzero ref, a slide joint, a fixed body
     (no joint) and an end-effector site. Not a real robot. -->
<mujoco model="arm5">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="base_link" pos="0.1 -0.2 0.3" quat="0.9238795 0 0 0.3826834">
      <geom type="cylinder" size="0.05 0.05" mass="1"/>
      <body name="link1" pos="0 0 0.1">
        <joint name="j1" type="hinge" axis="0 0 1" range="-2.9 2.9"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.03" mass="1"/>
        <body name="link2" pos="0 0.02 0.3" euler="0.3 -0.2 0.1">
          <joint name="j2" type="hinge" axis="0 1 0.2" pos="0 0 0.05" ref="0.25" range="-1.5 1.5"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
          <body name="link3" pos="0.3 0 0">
            <joint name="j3" type="slide" axis="1 0 0" range="-0.1 0.2"/>
            <geom type="box" size="0.05 0.03 0.03" mass="0.5"/>
            <body name="bracket" pos="0.05 0 0.02" quat="0.7071068 0.7071068 0 0">
              <geom type="sphere" size="0.02" mass="0.1"/>
              <body name="link4" pos="0.1 0 0">
                <joint name="j4" type="hinge" axis="1 1 0"/>
                <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.5"/>
                <body name="link5" pos="0.2 0 0" euler="0 0.5 0">
                  <joint name="j5" type="hinge" axis="0 0 1" pos="0.01 0.02 0" range="-3 3"/>
                  <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.02" mass="0.3"/>
                  <site name="tool" pos="0.12 0.01 -0.02" euler="0.1 0.2 0.3"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
