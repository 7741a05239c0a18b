<!--
  Template scene for pneugym's bending actuator (pneugym/chain/builder.py).

  It is drawn for a chain of length 1 m whose fixed base sits 1.15 m above the ground (so no
  pose reaches it) and which lies along +x at rest, bending in the world x-z plane
  (chain-plane y = world z).  The builder
  scales every position and size in <worldbody> by the real chain length, then adds the links
  (one per bladder), the hinge joints, the `tip` site, the `side` camera, the position
  actuators (dynamic mode) and any obstacles.  Nothing here depends on the number of links.
-->
<mujoco model="pneugym_chain">
  <compiler angle="radian" autolimits="true"/>
  <!-- implicitfast integrates joint damping implicitly: stable at 2 ms with the default gains -->
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <!-- small shadow map and no multisampling: ~100 fps at 320x240 on llvmpipe -->
    <quality shadowsize="1024" offsamples="0"/>
    <headlight ambient="0.22 0.22 0.22" diffuse="0.22 0.22 0.22" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="50"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.80 0.82 0.84" rgb2="0.70 0.73 0.76"
             width="128" height="128"/>
    <material name="ground" texture="grid" texrepeat="6 6" reflectance="0"/>
    <material name="backdrop" rgba="0.80 0.83 0.87 1"/>
    <material name="mount" rgba="0.30 0.32 0.36 1"/>
    <material name="obstacle" rgba="0.80 0.32 0.26 1"/>
  </asset>

  <default>
    <!-- Links touch obstacles and ground (conaffinity 1) but never each other. -->
    <default class="bladder">
      <geom type="capsule" contype="1" conaffinity="0" condim="3" friction="0.6 0.005 0.0001"
            group="1"/>
    </default>
    <default class="scenery">
      <geom contype="0" conaffinity="1" condim="3" group="0"/>
    </default>
    <default class="obstacle">
      <geom type="box" contype="0" conaffinity="1" condim="3" material="obstacle" group="2"
            solref="0.005 1"/>
    </default>
  </default>

  <worldbody>
    <light name="key" directional="true" pos="-0.5 -2 3" dir="0.15 0.9 -0.4" castshadow="true"
           diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>
    <light name="fill" directional="true" pos="1 -2 1.5" dir="-0.3 0.9 -0.3" castshadow="false"
           diffuse="0.15 0.15 0.15" specular="0 0 0"/>
    <geom name="ground" class="scenery" type="plane" pos="0 0 0" size="3 3 0.05"
          material="ground"/>
    <geom name="backdrop" class="scenery" type="box" pos="0 0.6 1.15" size="3 0.01 1.8"
          material="backdrop"/>
    <body name="base" pos="0 0 1.15">
      <!-- decoration only: the first links overlap it, and the base is welded to the world,
           so MuJoCo's parent-child contact filter would not exclude them -->
      <geom name="mount" class="scenery" type="box" pos="-0.05 0 0" size="0.05 0.12 0.12"
            material="mount" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
