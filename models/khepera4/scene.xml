<mujoco model="khepera4 scene">
  <include file="khepera4.xml"/>

  <!-- implicitfast: stable at every wheel gain and timestep tried (README, "Measured here"). -->
  <option timestep="0.002" integrator="implicitfast"/>

  <statistic center="0 0 0.1" extent="2.5"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="120" elevation="-35"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="4 4"
      reflectance="0.05"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
    <!--
      Hostile target H and the three circles of the paper: a mocap body (kinematic: no joint, no
      mass, moved by setting its mocap_pos) holding sites only, so it makes no contacts and is
      invisible to rangefinders. The circle discs are children of the target body, so they stay
      centred on H as it moves. KheperaPhysics.place_markers puts the body at H(0) and resizes the
      discs from the scenario when a run starts (the sizes here are placeholders);
      KheperaPhysics.follow_target moves it along the scenario's target path on the simulation
      clock. Translucent discs, stacked with the safety disc on top; where they overlap the
      colours blend (safety reads red-orange).
    -->
    <body name="target" mocap="true" pos="0 0 0">
      <site name="target" type="cylinder" size="0.01 0.1" pos="0 0 0.1" rgba="0.45 0.0 0.0 1"/>
      <site name="circle_desired" type="cylinder" size="1.0 0.0005" pos="0 0 0.0005"
        rgba="0.1 0.8 0.3 0.2"/>
      <site name="circle_auxiliary" type="cylinder" size="0.8 0.0005" pos="0 0 0.0015"
        rgba="1.0 0.7 0.0 0.3"/>
      <site name="circle_safety" type="cylinder" size="0.5 0.0005" pos="0 0 0.0025"
        rgba="0.9 0.0 0.0 0.6"/>
    </body>
  </worldbody>
</mujoco>
