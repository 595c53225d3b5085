"""Tiny MJCF models the MuJoCo-robot tests build specs from."""

TWO_LINK = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="ball" type="sphere" size="0.06" pos="0.45 0 0.9" contype="0" conaffinity="0"/>
    <geom name="crate" type="box" size="0.05 0.05 0.04" pos="0.3 0 0.05" contype="0"
      conaffinity="0"/>
    <body name="upper" pos="0 0 0.5">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.3" armature="0.02"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.04" mass="1.2"/>
      <body name="fore" pos="0.4 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.2" armature="0.01"
          range="-2.5 2.5"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="0.7"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="10" ctrlrange="-1 1"/>
    <position joint="elbow" kp="20" kv="1" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
"""
