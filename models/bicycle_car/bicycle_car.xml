<!--
  Planar car for lateral dynamics: seeds 001_c599f710974b27ab.txt (Boukhari et al. 2016,
  Table I, eqs. 1-7) and 002_836f6228d3cfd55a.txt (4WS vehicle, eqs. 1-11).

    beta' = (F_f cos d_f + F_r cos d_r + F_v) / (m V) - r                 (seed 001 eq. 4, seed 002 eq. 2)
    r'    = (a F_f cos d_f - b F_r cos d_r + l_w F_v) / J
    F_i   = D sin(C atan(B al - E (B al - atan(B al))))                   (seed 001 eqs. 5-6)
    al_f  = d_f - atan((v + a r) / u),  al_r = d_r - atan((v - b r) / u)   (seed 001 eq. 7, exact kinematics)

  MuJoCo does the rigid bodies: the unsprung frame `car` on slide x, slide y (world) and the
  yaw hinge, and the sprung `chassis` on a roll hinge (suspension spring and damper, the CG
  height: an unmodeled dynamic for the observers). Axle tyre forces (magic formula), the
  longitudinal speed hold and the wind gust F_v are applied once per physics step through
  xfrc_applied of `car` by BicycleCarMujoco.custom_physics() (mjfault/plants/bicycle_car/mujoco_plant.py).
  The steering servos are first-order lags with a rate limit: custom_physics() feeds each
  filterexact servo the target act + clamp(cmd - act, +- R h / (1 - exp(-h / tau))), which
  moves the angle by exactly R h per step of length h while the limit R binds.

  The numbers are seed 001's vehicle (vehicle="seed001"); vehicle="seed002" rewrites masses,
  inertias, axle sites and tyre numerics after compiling. Every number is derived in
  README.md and equals the constants of the Python module (tests/test_bicycle_car_model.py).
-->
<mujoco model="bicycle_car">
  <compiler angle="radian" autolimits="true"/>

  <!-- Semi-implicit Euler at 1 ms: the tyre forces are held over the step anyway (computed
       once per step), so RK4 stages would only repeat them. Fastest modes (measured, with
       roll): at 20 m/s -7.9 +- 6.2j, -7.8 +- 8.3j, servos -25 rad/s; at 5 m/s -46.8 (seed 001),
       -81.3 (seed 002) rad/s: h |lambda| <= 0.08. -->
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <!-- userdata[0]: wind-gust lateral force F_v [N] (set_gust). actuator user[0]: steering
       rate limit [rad/s]. -->
  <size nuserdata="1" nuser_actuator="1"/>

  <custom>
    <!-- Axle magic formula B [1/rad], C [-], D [N] (peak axle force at mu = 1), E [-]:
         fitted to seed 001's identified TS tyre (9), (11)-(12), per tyre x 2 (README "Tyres").
         Cornering stiffness B C D: front 103432.7, rear 101962.8 N/rad. -->
    <numeric name="tire_front" data="12.63 1.411 5804 -0.2"/>
    <numeric name="tire_rear" data="11.39 1.63 5492 -0.02"/>
    <!-- speed-hold gain k_v [1/s]: u' = k_v (V - u) -->
    <numeric name="speed_hold" data="10"/>
  </custom>

  <default>
    <default class="bicycle_car">
      <joint armature="0" damping="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="2" rgba="0.75 0.1 0.1 1"/>
      <site group="3" size="0.05"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 30" dir="0 0 -1" directional="true"/>
    <!-- The road. friction[0] is the adhesion mu of the tyre model (contacts are off). -->
    <geom name="road" type="plane" size="0 0 1" friction="1 0.005 0.0001" rgba="0.35 0.35 0.38 1"
          contype="0" conaffinity="0"/>
    <!-- Unsprung frame at the CG, ground level; body x forward, y left, z up. -->
    <body name="car" childclass="bicycle_car">
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <!-- 13 % of m and of J (our split): 195 kg, Izz = 287.04 kg m^2. -->
      <inertial pos="0 0 0" mass="195" diaginertia="150 150 287.04"/>
      <site name="cg" pos="0 0 0"/>
      <site name="front_axle" pos="1.0065 0 0"/>
      <site name="rear_axle" pos="-1.4625 0 0"/>
      <site name="wind_point" pos="0.4 0 0"/>
      <site name="look_ahead" pos="5 0 0"/>
      <geom name="front_wheel" type="cylinder" size="0.3 0.1" pos="1.0065 0 0.3" euler="1.5707963 0 0"
            rgba="0.1 0.1 0.1 1"/>
      <geom name="rear_wheel" type="cylinder" size="0.3 0.1" pos="-1.4625 0 0.3" euler="1.5707963 0 0"
            rgba="0.1 0.1 0.1 1"/>
      <!-- Sprung mass on the roll axis (0.1 m above ground), CG 0.45 m above it. Spring
           88280.06 N m/rad (4 deg/g roll gradient), damper 5922.94 N m s/rad (zeta = 0.4). -->
      <body name="chassis" pos="0 0 0.1">
        <joint name="roll" type="hinge" axis="1 0 0" stiffness="88280.06" damping="5922.94"/>
        <inertial pos="0 0 0.45" mass="1305" diaginertia="400 1920.96 1920.96"/>
        <geom name="body_shell" type="box" size="2.1 0.85 0.35" pos="-0.228 0 0.5"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Steering commands [rad] (the plant's inputs). No force, no dynamics: custom_physics()
         reads them. -->
    <general name="steer_front" joint="yaw" gainprm="0" biastype="none" ctrlrange="-0.6 0.6"/>
    <general name="steer_rear" joint="yaw" gainprm="0" biastype="none" ctrlrange="-0.2 0.2"/>
    <!-- Steering servos: act = road-wheel angle [rad], act' = (c - act) / 0.04 s with
         c = act + clamp(cmd - act, +- R h / (1 - exp(-h / tau))) set by custom_physics()
         (R = user[0] = 0.8 rad/s, h the physics step), so the angle moves by at most R h per step. Zero gain: the tyre forces come from custom_physics(). -->
    <general name="front_servo" joint="yaw" dyntype="filterexact" dynprm="0.04" gainprm="0"
             biastype="none" ctrlrange="-0.6 0.6" actlimited="true" actrange="-0.6 0.6" user="0.8"/>
    <general name="rear_servo" joint="yaw" dyntype="filterexact" dynprm="0.04" gainprm="0"
             biastype="none" ctrlrange="-0.2 0.2" actlimited="true" actrange="-0.2 0.2" user="0.8"/>
  </actuator>

  <sensor>
    <!-- Logging sensors (SI); the plant's outputs are computed from qpos/qvel/qacc and the road. -->
    <jointvel name="yaw_rate_gyro" joint="yaw"/>
    <jointpos name="roll_angle" joint="roll"/>
    <framepos name="cg_position" objtype="site" objname="cg"/>
  </sensor>

  <keyframe>
    <!-- Straight driving at seed 001's V = 20 m/s along world x (the speed option rewrites qvel). -->
    <key name="operating_point" qpos="0 0 0 0" qvel="20 0 0 0" act="0 0" ctrl="0 0 0 0"/>
  </keyframe>
</mujoco>
