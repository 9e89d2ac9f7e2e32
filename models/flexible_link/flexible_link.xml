<!--
  Single-link flexible-joint robot arm: seed 004_429384d5be43a514.txt, section 4, eq. (27).

    Jm thm'' =  k (thl - thm) - Sm thm' + Ktau u
    Jl thl'' = -k (thl - thm) - Sl thl' - m g b sin(thl)

  Every number is derived in README.md and equals the constants of
  mjfault/design_models/flexible_link.py and mjfault/plants/flexible_link.py
  (tests/test_flexible_link_model.py checks it).
  Motor rotor and link are two bodies hinged about the same horizontal axis (y);
  they touch only through the torsional spring, the fixed tendon joint_spring
  (length thl - thm, rest length 0). The link hangs down at thl = 0.
-->
<mujoco model="flexible_link">
  <compiler angle="radian" autolimits="true"/>

  <!-- RK4 at 1e-4 s: the same integrator and step as the nominal ODE plant,
       so MuJoCo-vs-nominal differences are model differences, not integrator ones. -->
  <option timestep="0.0001" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="flexible_link">
      <joint type="hinge" axis="0 1 0" armature="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="2"/>
      <site group="3" size="0.006"/>
      <default class="rotor">
        <geom type="cylinder" size="0.04 0.015" rgba="0.25 0.25 0.3 1"/>
      </default>
      <default class="link">
        <geom type="capsule" size="0.012" rgba="0.85 0.45 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.6 -1.2 1.0" dir="-0.5 1 -0.8"/>
    <body name="base" childclass="flexible_link">
      <geom name="housing" type="cylinder" size="0.045 0.03" pos="0 -0.1 0" zaxis="0 1 0"
            rgba="0.15 0.15 0.18 1"/>
      <site name="axis" pos="0 0 0"/>
    </body>

    <!-- Rotor: centre of mass on the axis, so gravity exerts no torque on it;
         only Iyy = Jm matters (the mass 0.1 kg and Ixx, Izz do not enter the dynamics). -->
    <body name="motor_rotor" pos="0 -0.06 0" childclass="flexible_link">
      <joint name="motor" damping="0.0083"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="0.00222 0.0037 0.00222"/>
      <geom name="rotor" class="rotor" zaxis="0 1 0"/>
      <site name="rotor_mark" pos="0 0 0.035"/>
    </body>

    <!-- Link: m = 0.21 kg, centre of mass b = 0.15 m below the axis at thl = 0;
         Iyy about the COM = Jl - m b^2 = 0.093 - 0.21 * 0.15^2 = 0.088275 kg m^2. -->
    <body name="link" childclass="flexible_link">
      <joint name="link" damping="0.02"/>
      <inertial pos="0 0 -0.15" mass="0.21" diaginertia="0.088275 0.088275 0.0005"/>
      <geom name="link_bar" class="link" fromto="0 0 0 0 0 -0.3"/>
      <geom name="link_hub" class="link" type="cylinder" size="0.025 0.01" zaxis="0 1 0"/>
      <site name="link_com" pos="0 0 -0.15"/>
      <site name="link_tip" pos="0 0 -0.3"/>
    </body>
  </worldbody>

  <tendon>
    <!-- Torsional joint spring k = 0.18 N m/rad on thl - thm. -->
    <fixed name="joint_spring" stiffness="0.18" springlength="0">
      <joint joint="link" coef="1"/>
      <joint joint="motor" coef="-1"/>
    </fixed>
  </tendon>

  <actuator>
    <!-- ctrl is the amplifier voltage u [V]; torque = Ktau u with Ktau = 0.08 N m/V. -->
    <motor name="motor" joint="motor" gear="0.08" ctrlrange="-30 30"/>
  </actuator>

  <sensor>
    <!-- The measured outputs of eq. (29), C = rows theta_m, omega_m, omega_l ... -->
    <jointpos name="theta_m" joint="motor"/>
    <jointvel name="omega_m" joint="motor"/>
    <jointvel name="omega_l" joint="link"/>
    <!-- ... and the unmeasured link angle, for logging. -->
    <jointpos name="theta_l" joint="link"/>
  </sensor>

  <keyframe>
    <key name="operating_point" qpos="0 0" qvel="0 0" ctrl="0"/>
  </keyframe>
</mujoco>
