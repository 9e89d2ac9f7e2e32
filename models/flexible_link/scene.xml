<!-- A viewing scene for the flexible link: python -m mujoco.viewer -mjcf=models/flexible_link/scene.xml -->
<mujoco model="flexible_link scene">
  <include file="flexible_link.xml"/>

  <statistic center="0 0 -0.12" extent="0.5"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="90" elevation="-10"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
  </asset>

  <worldbody>
    <camera name="front" pos="0 -1.3 -0.1" xyaxes="1 0 0 0 0 1"/>
  </worldbody>
</mujoco>
