<!--
  Pump-controlled cylinder ("mini motion package" EHA): seed 000_8930b98878fd397e.txt,
  section 2, eqs. (1)-(7), Table 1 and the matrices of section 6.1.

    Mp x'' = S1 p1 - S2 p2 - Bv x' - Ksp x - Nfrc(x')                          (1)-(3)
    p1' = beta / (V01 + S1 x) (Dp w + Q1v - Qi - S1 x')                           (6)
    p2' = beta / (V02 - S2 x) (-Dp w + Q2v + Qi + S2 x')                          (7)

  MuJoCo does the mechanics (slide joint: mass, spring Ksp, viscous damping Bv,
  Coulomb + static friction as frictionloss, end stops as the joint range). The two
  chamber pressures are the activations of the actuators chamber1 / chamber2
  (force = gear * act = S1 p1 and -S2 p2 on the piston); they are integrated once per
  physics step by HydraulicSliderMujoco.custom_physics() (mjfault/plants/hydraulic_slider.py),
  which also applies the velocity-dependent (Stribeck) part of eq. (3), the pump flow,
  internal leakage and the pilot-operated check valves. actrange = [0, relief]: an ideal
  relief valve and the cavitation floor. Every number is derived in README.md and equals
  the constants of mjfault/plants/hydraulic_slider.py (tests/test_hydraulic_slider_model.py).
-->
<mujoco model="hydraulic_slider">
  <compiler angle="radian" autolimits="true"/>

  <!-- Semi-implicit Euler (joint damping implicit) at 1e-4 s: the hydraulic spring is
       beta S^2 / V ~ 1.2e7 N/m at mid-stroke (1300 rad/s with Mp = 7 kg) and 1e8 N/m
       near the rod-side stop; the pressures are updated before the force (README). -->
  <!-- No warm start of the friction constraint: a step then depends on the state alone, so
       mujoco.rollout (which cannot carry it between calls) steps a batch of runs exactly as
       mj_step steps one run (states moved by ~1e-14 relative when it was switched off). -->
  <option timestep="0.0001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" warmstart="disable"/>
  </option>

  <!-- userdata[0]: integral state of the servo drive's pressure loop (drive="pressure"). -->
  <size nuserdata="1"/>

  <default>
    <default class="hydraulic_slider">
      <geom contype="0" conaffinity="0" group="2"/>
      <site group="3" size="0.004"/>
      <!-- A chamber: act = pressure [Pa], act' = ctrl (only used by linearize()),
           actuator force = act, joint force = gear * act. -->
      <default class="chamber">
        <general dyntype="integrator" gaintype="fixed" gainprm="1" biastype="none"
                 actlimited="true" actrange="0 20000000"/>
      </default>
      <!-- A command carrier: ctrl is read by the custom physics, the actuator applies no force. -->
      <default class="command">
        <general dyntype="none" gaintype="fixed" gainprm="0" biastype="none"/>
      </default>
      <default class="steel">
        <geom rgba="0.55 0.57 0.6 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.2 -0.8 0.6" dir="-0.2 1 -0.7"/>
    <!-- The cylinder barrel, fixed to the world, axis along x; piston at x = 0 is mid-stroke. -->
    <body name="cylinder" childclass="hydraulic_slider">
      <geom name="barrel" type="cylinder" size="0.03 0.11" pos="-0.03 0 0" zaxis="1 0 0"
            rgba="0.2 0.3 0.45 0.35"/>
      <geom name="head_cap" type="cylinder" size="0.034 0.006" pos="-0.146 0 0" zaxis="1 0 0"
            rgba="0.2 0.3 0.45 1"/>
      <geom name="rod_cap" type="cylinder" size="0.034 0.006" pos="0.086 0 0" zaxis="1 0 0"
            rgba="0.2 0.3 0.45 1"/>
      <site name="head_port" pos="-0.14 0 0.03"/>
      <site name="rod_port" pos="0.08 0 0.03"/>
    </body>

    <!-- Piston and rod: 2 kg of the equivalent mass Mp = 7 kg (README). -->
    <body name="piston" childclass="hydraulic_slider">
      <!-- Ksp = 3882 N/m, Bv = 10250 N s/m, breakaway friction Nc + Ns = 15 + 10 N,
           end stops at +-35 mm (stiff limit: time constant 1 ms, critically damped). -->
      <joint name="piston" type="slide" axis="1 0 0" range="-0.035 0.035"
             stiffness="3882" springref="0" damping="10250" frictionloss="25"
             armature="0" solreflimit="0.001 1"
             solreffriction="0.0005 1" solimpfriction="0.999 0.999 0.001"/>
      <inertial pos="0 0 0" mass="2" diaginertia="0.0005 0.0004 0.0004"/>
      <geom name="piston_head" class="steel" type="cylinder" size="0.0203 0.01" zaxis="1 0 0"/>
      <geom name="rod" class="steel" type="capsule" size="0.009" fromto="0 0 0 0.2 0 0"/>
      <site name="piston_face" pos="0 0 0"/>

      <!-- The load carried by the rod end: 5 kg (a payload fault changes this mass). -->
      <body name="load" pos="0.22 0 0">
        <inertial pos="0 0 0" mass="5" diaginertia="0.006 0.006 0.006"/>
        <geom name="load_block" type="box" size="0.03 0.05 0.05" rgba="0.85 0.45 0.1 1"/>
        <site name="load_center" pos="0 0 0"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Chamber pressures p1 (head side, S1 = Ah = 0.0013 m^2) and p2 (rod side,
         S2 = Ar = 9.4e-4 m^2): the piston force S1 p1 - S2 p2 of eq. (1). -->
    <general name="chamber1" class="chamber" joint="piston" gear="0.0013"/>
    <general name="chamber2" class="chamber" joint="piston" gear="-0.00094"/>
    <!-- Pump speed w [rad/s]; flow Dp w / (2 pi), Dp = 3.5e-6 m^3/rev; +-3000 rpm. -->
    <general name="pump" class="command" joint="piston" ctrlrange="-314.159265 314.159265"/>
    <!-- Load-pressure command u = p1 - (S2/S1) p2 [Pa] for the servo drive's pressure
         loop (drive="pressure"): the paper's u of eq. (8) and section 6.1. -->
    <general name="load_pressure" class="command" joint="piston" ctrlrange="-20000000 20000000"/>
  </actuator>

  <sensor>
    <!-- The measured outputs of the design model: piston position and velocity ... -->
    <jointpos name="position" joint="piston"/>
    <jointvel name="velocity" joint="piston"/>
    <!-- ... and, for logging, the chamber pressures [Pa] and the hydraulic force S1 p1 - S2 p2 [N]. -->
    <actuatorfrc name="p1" actuator="chamber1"/>
    <actuatorfrc name="p2" actuator="chamber2"/>
    <jointactuatorfrc name="hydraulic_force" joint="piston"/>
  </sensor>

  <keyframe>
    <!-- Mid-stroke at rest, spring relaxed: p1 at the accumulator precharge 5 MPa and
         p2 = (S1/S2) 5 MPa = 6914893.617 Pa so that S1 p1 - S2 p2 = 0. -->
    <key name="operating_point" qpos="0" qvel="0" act="5000000 6914893.617021277" ctrl="0 0 0 0"/>
  </keyframe>
</mujoco>
