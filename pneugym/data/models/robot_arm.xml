<!-- The shipped two-segment arm (robot_arm.toml): a 4 cm shoulder segment of three
     links (joints s0-s2) and a 3 cm elbow segment (e0-e2), nested hinges about -y, so a
     positive angle bends the arm toward +z; the site "tip" is the end of the last link. -->
<mujoco model="pneugym_arm">
  <visual><global offwidth="640" offheight="640"/></visual>
  <worldbody>
    <light pos="0 -0.3 0.3" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0 0 -0.02" size="0.2 0.2 0.01" rgba="0.85 0.85 0.85 1"/>
    <geom name="mount" type="box" pos="-0.006 0 0" size="0.006 0.01 0.01" rgba="0.3 0.3 0.3 1"/>
    <camera name="side" pos="0.035 -0.22 0.03" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <body name="s0" pos="0 0 0">
      <joint name="s0" type="hinge" axis="0 -1 0"/>
      <geom type="capsule" fromto="0 0 0 0.01333 0 0" size="0.003"/>
      <body name="s1" pos="0.01333 0 0">
        <joint name="s1" type="hinge" axis="0 -1 0"/>
        <geom type="capsule" fromto="0 0 0 0.01333 0 0" size="0.003"/>
        <body name="s2" pos="0.01333 0 0">
          <joint name="s2" type="hinge" axis="0 -1 0"/>
          <geom type="capsule" fromto="0 0 0 0.01334 0 0" size="0.003"/>
          <body name="e0" pos="0.01334 0 0">
            <joint name="e0" type="hinge" axis="0 -1 0"/>
            <geom type="capsule" fromto="0 0 0 0.01 0 0" size="0.0025"/>
            <body name="e1" pos="0.01 0 0">
              <joint name="e1" type="hinge" axis="0 -1 0"/>
              <geom type="capsule" fromto="0 0 0 0.01 0 0" size="0.0025"/>
              <body name="e2" pos="0.01 0 0">
                <joint name="e2" type="hinge" axis="0 -1 0"/>
                <geom type="capsule" fromto="0 0 0 0.01 0 0" size="0.0025"/>
                <site name="tip" pos="0.01 0 0" size="0.002"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
