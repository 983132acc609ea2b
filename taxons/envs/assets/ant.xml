<!--
  The four-legged ant of the paper, with the standard ant's dimensions: a torso sphere of
  radius 0.25 m, four legs of a hip link (0.28 m), a thigh (0.28 m) and a shin (0.57 m), capsules
  of radius 0.08 m, eight hinge joints driven by motors of gear 150 with controls in [-1, 1].
  The floor is a 7 m x 7 m patch (the coverage bounds, [-3.5, 3.5]^2); the episode ends when the
  torso reaches |x| = 3 or |y| = 3. The camera "top" looks straight down on the whole patch.
-->
<mujoco model="taxons-ant">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4"/>
  <visual>
    <global offwidth="64" offheight="64"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <default>
    <joint limited="true" armature="1" damping="1"/>
    <geom condim="3" conaffinity="0" density="5.0" friction="1 0.5 0.5" margin="0.01"
          rgba="0.85 0.45 0.1 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="150"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" conaffinity="1" rgba="0.9 0.9 0.9 1"/>
    <camera name="top" pos="0 0 6.4" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <body name="torso" pos="0 0 0.75">
      <freejoint name="root"/>
      <geom name="torso" type="sphere" size="0.25" rgba="0.1 0.2 0.8 1"/>
      <body name="front_left_hip">
        <geom type="capsule" size="0.08" fromto="0 0 0 0.2 0.2 0"/>
        <body name="front_left_thigh" pos="0.2 0.2 0">
          <joint name="hip_1" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom type="capsule" size="0.08" fromto="0 0 0 0.2 0.2 0"/>
          <body name="front_left_shin" pos="0.2 0.2 0">
            <joint name="ankle_1" type="hinge" axis="-1 1 0" range="30 70"/>
            <geom type="capsule" size="0.08" fromto="0 0 0 0.4 0.4 0"/>
          </body>
        </body>
      </body>
      <body name="front_right_hip">
        <geom type="capsule" size="0.08" fromto="0 0 0 -0.2 0.2 0"/>
        <body name="front_right_thigh" pos="-0.2 0.2 0">
          <joint name="hip_2" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom type="capsule" size="0.08" fromto="0 0 0 -0.2 0.2 0"/>
          <body name="front_right_shin" pos="-0.2 0.2 0">
            <joint name="ankle_2" type="hinge" axis="1 1 0" range="-70 -30"/>
            <geom type="capsule" size="0.08" fromto="0 0 0 -0.4 0.4 0"/>
          </body>
        </body>
      </body>
      <body name="back_left_hip">
        <geom type="capsule" size="0.08" fromto="0 0 0 -0.2 -0.2 0"/>
        <body name="back_left_thigh" pos="-0.2 -0.2 0">
          <joint name="hip_3" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom type="capsule" size="0.08" fromto="0 0 0 -0.2 -0.2 0"/>
          <body name="back_left_shin" pos="-0.2 -0.2 0">
            <joint name="ankle_3" type="hinge" axis="-1 1 0" range="-70 -30"/>
            <geom type="capsule" size="0.08" fromto="0 0 0 -0.4 -0.4 0"/>
          </body>
        </body>
      </body>
      <body name="back_right_hip">
        <geom type="capsule" size="0.08" fromto="0 0 0 0.2 -0.2 0"/>
        <body name="back_right_thigh" pos="0.2 -0.2 0">
          <joint name="hip_4" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom type="capsule" size="0.08" fromto="0 0 0 0.2 -0.2 0"/>
          <body name="back_right_shin" pos="0.2 -0.2 0">
            <joint name="ankle_4" type="hinge" axis="1 1 0" range="30 70"/>
            <geom type="capsule" size="0.08" fromto="0 0 0 0.4 -0.4 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hip_1"/>
    <motor joint="ankle_1"/>
    <motor joint="hip_2"/>
    <motor joint="ankle_2"/>
    <motor joint="hip_3"/>
    <motor joint="ankle_3"/>
    <motor joint="hip_4"/>
    <motor joint="ankle_4"/>
  </actuator>
</mujoco>
