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

  <default>
    <joint damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom contype="0" conaffinity="0"/>
  </default>

  <include file="./common/arena.xml"/>

  <worldbody>
    <geom name="water" type="plane" size="200 200 0.1" pos="60 60 -0.4" material="water"/>
    <site name="goal" pos="100 100 0" size="2 2 0.05" type="cylinder" material="goal"/>
    <body name="usv" pos="0 0 0">
      <inertial pos="0 0 0" mass="100" diaginertia="10 40 40"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="hull" type="box" size="1.0 0.4 0.25" material="hull"/>
      <geom name="bow" type="cylinder" fromto="1.0 0 0 1.0 0 0.0001" size="0.4" material="hull"
            euler="0 0 0"/>
      <geom name="cabin" type="box" pos="-0.2 0 0.4" size="0.4 0.3 0.15" material="hull_dark"/>
      <geom name="propeller" type="cylinder" fromto="-1.0 0 -0.1 -1.15 0 -0.1" size="0.15"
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
