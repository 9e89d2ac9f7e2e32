<!-- A cart on a spring: the small plant tests/test_extra_plant.py registers from outside the
     package. m = 2 kg, k = 50 N/m, c = 4 N s/m, force in N. -->
<mujoco model="test_cart">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 0"/>
  <worldbody>
    <body name="cart">
      <joint name="slide" type="slide" axis="1 0 0" stiffness="50" damping="4"/>
      <geom name="box" type="box" size="0.1 0.1 0.1" mass="2"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="slide" gear="1"/>
  </actuator>
  <sensor>
    <jointpos name="position" joint="slide"/>
    <jointvel name="velocity" joint="slide"/>
  </sensor>
  <keyframe>
    <key name="operating_point" qpos="0" qvel="0" ctrl="0"/>
  </keyframe>
</mujoco>
