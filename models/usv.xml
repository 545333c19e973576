<!-- hetpg USV: the paper's Sec. 3.4 underactuated surface vessel, positioned by USBL.

  State s = (x, y, theta, theta_dot). The hull moves at the constant surge speed V = 5 m/s and is
  steered by a yaw-rate command omega in [-15, 15] deg/s (ctrl in rad/s).
  Delta = 0.5 s control step = 50 physics steps of 0.01 s (Euler).
  Sources of every constant:
    mass 100 kg, inertia (10, 40, 40) kg m^2   nominal for a 2 m survey USV; the paper's model is
                     kinematic, and every force below scales with the mass, so the motion does
                     not depend on it.
    surge thruster   gear 1000 N at ctrl 1, balanced by the linear surge drag 100 kg * 2 /s * u:
                     the speed settles at V = 1000 / 200 = 5 m/s (paper: V = 5 m/s), with a
                     0.5 s time constant that restores V after a turn.
    sway drag        linear, 20 /s: strong enough that the hull does not side-slip (steady drift
                     angle u r / 20 < 0.8 deg at the 15 deg/s limit), as the paper's kinematic model
                     assumes; supplied by the hetpg.hydrodynamics passive-force plugin.
    yaw-rate lag     the paper's theta_dot' = theta_dot + (Delta / tau)(omega - theta_dot), tau =
                     3 steps' worth in its equation (Delta / tau = 1/6). A velocity servo on the
                     yaw hinge, force kv (omega - theta_dot), integrated by Euler over n = 50
                     substeps of h = 0.01 s multiplies the rate error by (1 - h kv / I)^n per step;
                     kv = I (1 - (5/6)^(1/n)) / h = 14.559163917098328 N m s makes that exactly 5/6,
                     the paper's lag at every control step.
    noise            hetpg.usbl alpha_a = 1 m, alpha_x = 1e-4 m^-2 (Sec. 3.1).
  No contacts: the hull floats at z = 0 on slide joints x, y and the hinge yaw. -->
<mujoco model="usv">
  <include file="./common/skybox.xml"/>
  <include file="./common/visual.xml"/>
  <include file="./common/materials.xml"/>

  <extension>
    <plugin plugin="hetpg.usbl"/>
    <plugin plugin="hetpg.hydrodynamics"/>
  </extension>

  <option timestep="0.01" integrator="Euler"/>

  <!-- The arena's centre and size, as compiled from beacon, water and goal: MuJoCo scales the
       clip planes and haze of every view by extent, so it is pinned rather than derived from
       whatever the model holds (the goal site's position is a placeholder). -->
  <statistic center="47.745 47.745 -0.4" extent="104.51"/>

  <asset>
    <!-- Convex hulls of these points: x forward, y left, z up; the water is at z = -0.4. -->
    <mesh name="usv_hull"
          vertex="-1.0 0.42 0.05   -1.0 -0.42 0.05   0.25 0.42 0.05   0.25 -0.42 0.05
                  0.8 0.24 0.05    0.8 -0.24 0.05    1.15 0 0.1
                  -1.0 0.36 -0.35  -1.0 -0.36 -0.35  0.25 0.34 -0.35  0.25 -0.34 -0.35
                  0.75 0.12 -0.3   0.75 -0.12 -0.3
                  -1.0 0 -0.5      0.55 0 -0.5      0.95 0 -0.2"/>
    <mesh name="usv_deck"
          vertex="-0.98 0.38 0.05  -0.98 -0.38 0.05  0.25 0.38 0.05  0.25 -0.38 0.05
                  0.78 0.2 0.05    0.78 -0.2 0.05    1.08 0 0.08
                  -0.98 0.38 0.1   -0.98 -0.38 0.1   0.25 0.38 0.1   0.25 -0.38 0.1
                  0.78 0.2 0.1     0.78 -0.2 0.1     1.08 0 0.12"/>
  </asset>

  <default>
    <joint damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom contype="0" conaffinity="0"/>
  </default>

  <include file="./common/arena.xml"/>

  <worldbody>
    <geom name="water" type="plane" size="200 200 0.1" pos="60 60 -0.4" material="water"/>
    <!-- A placeholder position: the task writes Navigate.GOAL (envs/usv.py) here. -->
    <site name="goal" pos="0 0 0" size="2 2 0.05" type="cylinder" material="goal"/>
    <body name="usv" pos="0 0 0">
      <inertial pos="0 0 0" mass="100" diaginertia="10 40 40"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <!-- Visual only (no contacts, and the inertial above sets mass and inertia): a V-bottomed
           hull with a pointed bow and its waterline at the water's surface, a low deck, a
           steering console with a GNSS mast, an outboard motor. -->
      <geom name="hull" type="mesh" mesh="usv_hull" material="hull"/>
      <geom name="deck" type="mesh" mesh="usv_deck" material="deck"/>
      <geom name="console" type="box" pos="-0.25 0 0.22" size="0.16 0.2 0.12" material="hull_dark"/>
      <geom name="windscreen" type="box" pos="-0.07 0 0.3" size="0.015 0.2 0.08" euler="0 -25 0"
            material="glass"/>
      <geom name="mast" type="cylinder" fromto="-0.35 0 0.34 -0.35 0 0.75" size="0.02"
            material="thruster"/>
      <geom name="gnss" type="cylinder" fromto="-0.35 0 0.75 -0.35 0 0.79" size="0.07"
            material="deck"/>
      <geom name="outboard" type="box" pos="-1.08 0 -0.05" size="0.07 0.08 0.22"
            material="thruster"/>
      <geom name="propeller" type="cylinder" fromto="-1.0 0 -0.42 -1.2 0 -0.42" size="0.1"
            material="thruster"/>
      <site name="thruster" pos="-1.0 0 0" size="0.05"/>
      <site name="transponder" pos="0 0 -0.3" size="0.2" material="transponder"/>
      <camera name="tracking" mode="trackcom" pos="-10 -10 9" xyaxes="1 -1 0 .5 .5 .7" fovy="60"/>
      <plugin plugin="hetpg.hydrodynamics">
        <config key="linear" value="-2 -20 0 0 0 0"/>
        <config key="quadratic" value="0 0 0 0 0 0"/>
        <config key="coupling" value="0 0"/>
        <config key="rigidbody" value="keep"/>
      </plugin>
    </body>
  </worldbody>

  <actuator>
    <motor name="surge" site="thruster" gear="1000 0 0 0 0 0" ctrlrange="0 1" ctrllimited="true"/>
    <velocity name="omega" joint="yaw" kv="14.559163917098328"
              ctrlrange="-0.2617993877991494 0.2617993877991494" ctrllimited="true"/>
  </actuator>

  <sensor>
    <plugin name="usbl" plugin="hetpg.usbl" objtype="site" objname="transponder">
      <config key="alpha_a" value="1"/>
      <config key="alpha_x" value="1e-4"/>
      <config key="seed" value="0"/>
      <config key="beacon" value="beacon"/>
    </plugin>
  </sensor>
</mujoco>
