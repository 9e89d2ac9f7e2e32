<!-- A viewing scene for the hydraulic slider: python -m mujoco.viewer -mjcf=models/hydraulic_slider/scene.xml -->
<mujoco model="hydraulic_slider scene">
  <include file="hydraulic_slider.xml"/>

  <statistic center="0.05 0 0" extent="0.45"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="90" elevation="-15"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
  </asset>

  <worldbody>
    <camera name="side" pos="0.05 -0.7 0.1" xyaxes="1 0 0 0 0.14 1"/>
  </worldbody>
</mujoco>
