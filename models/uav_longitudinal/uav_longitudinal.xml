<!--
  Fixed-wing UAV in its longitudinal plane: seed 003_05df4b6d9b2c6654.txt, section 5,
  eq. (25) and Table 1 (m = 28 kg, Iyy = 10.9 kg m^2, S = 1.8 m^2, c = 0.58 m, rho = 1.205).

    V'     = qbar S / m (CX1 + CXa a + CXa2 a^2) + T cos(a) / m - g sin(theta - a)
    a'     = [qbar S (CZ1 + CZa a) - T sin(a)] / (m V) + q + g cos(theta - a) / V
    q'     = qbar S c / Iyy (CM1 + CMe de + CMa a + CMq c q / (2V)),   qbar = rho V^2 / 2
    theta' = q

  MuJoCo does the rigid body (slide x, slide z, pitch hinge), gravity and thrust (a force
  along the body x axis at the centre of mass). Lift, drag and pitching moment are applied
  once per physics step at the centre of mass (xfrc_applied) by
  UavLongitudinalMujoco.custom_physics() (mjfault/plants/uav_longitudinal.py) from the
  air-relative velocity (wind in userdata[0:2]). The elevator servo is a first-order
  filter whose activation is the surface deflection [deg]; it applies no force itself.
  Every number is derived in README.md and equals the constants of the Python module
  (tests/test_uav_longitudinal_model.py).
-->
<mujoco model="uav_longitudinal">
  <compiler angle="radian" autolimits="true"/>

  <!-- RK4 at 1e-3 s, the nominal plant's step. Fastest mode at trim: the short period,
       -14.6 +- 7.0j rad/s, and the servo pole -20 rad/s (h |lambda| <= 0.02). -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <!-- userdata[0:2]: horizontal and vertical wind [m/s], world frame (set_wind()). -->
  <size nuserdata="2"/>

  <default>
    <default class="uav_longitudinal">
      <joint armature="0" damping="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="2" rgba="0.8 0.8 0.82 1"/>
      <site group="3" size="0.02"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0 -20 20" dir="0 1 -1" mode="trackcom"/>
    <!-- The airframe: body x = nose (thrust line and alpha reference), z = up at theta = 0.
         Altitude z = 0 at the operating point (density is constant, so only relative
         altitude matters). The pitch axis is -y so that theta > 0 is nose up. -->
    <body name="airframe" childclass="uav_longitudinal">
      <joint name="forward" type="slide" axis="1 0 0"/>
      <joint name="altitude" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 -1 0"/>
      <!-- Table 1: m = 28 kg, Iyy = 10.9 kg m^2. Ixx, Izz do not enter the planar dynamics
           (our values, triangle inequality holds: 8 + 10.9 >= 17). -->
      <inertial pos="0 0 0" mass="28" diaginertia="8 10.9 17"/>
      <geom name="fuselage" type="capsule" size="0.12" fromto="-1.2 0 0 0.9 0 0"/>
      <!-- Wing: span 1.8 / 0.58 = 3.103 m so that span x chord = S = 1.8 m^2. -->
      <geom name="wing" type="box" size="0.29 1.5517 0.02" pos="0.05 0 0.05" rgba="0.3 0.4 0.6 1"/>
      <geom name="tailplane" type="box" size="0.15 0.5 0.015" pos="-1.1 0 0.05" rgba="0.3 0.4 0.6 1"/>
      <geom name="fin" type="box" size="0.15 0.015 0.25" pos="-1.1 0 0.3" rgba="0.3 0.4 0.6 1"/>
      <site name="thrust_line" pos="0 0 0"/>
      <site name="imu" pos="0 0 0"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Thrust T [N] along the body x axis through the centre of mass (no moment). -->
    <general name="thrust" site="thrust_line" gear="1 0 0 0 0 0" ctrlrange="0 1000"/>
    <!-- Elevator servo: act' = (ctrl - act) / 0.05 s (exact first-order filter), act = the
         deflection [deg], trailing edge down positive, +-25 deg. Zero gain: the moment
         CMe de is applied by custom_physics() with the dynamic pressure. -->
    <general name="elevator" joint="pitch" dyntype="filterexact" dynprm="0.05" gaintype="fixed"
             gainprm="0" biastype="none" ctrlrange="-25 25" actlimited="true" actrange="-25 25"/>
  </actuator>

  <sensor>
    <!-- Logging sensors (SI); the plant's outputs V, alpha, q, theta in the paper's units
         are computed from qpos/qvel and the wind. -->
    <jointpos name="pitch_angle" joint="pitch"/>
    <jointvel name="pitch_rate_rad" joint="pitch"/>
    <jointvel name="ground_speed_x" joint="forward"/>
    <jointvel name="ground_speed_z" joint="altitude"/>
    <jointpos name="altitude_m" joint="altitude"/>
    <actuatorfrc name="thrust_force" actuator="thrust"/>
    <accelerometer name="accelerometer" site="imu"/>
  </sensor>

  <keyframe>
    <!-- Level trim at V = 100 m/s (section 5), gamma = 0: alpha = theta = 0.0037990130686906 rad
         (0.21767 deg), T = 231.25420340104 N, delta_e = 2.1506364151999544 deg
         (mjfault.design_models.uav_longitudinal.trim(); README "Trim"). -->
    <key name="operating_point" qpos="0 0 0.0037990130686906456" qvel="100 0 0"
         act="2.1506364151999544" ctrl="231.25420340104122 2.1506364151999544"/>
  </keyframe>
</mujoco>
