<!--
  A planar two-link arm in the vertical x-z plane, for decentralised control (fuzzyctl
  issue 12). Its dynamics in closed form (fuzzyctl.plants.two_link; tests compare qacc):

      M(q) q'' + C(q, q') q' + G(q) + B q' = tau

  Joints `shoulder` and `elbow`: hinges about -y, q = 0 with the link hanging straight
  down, positive counter-clockwise as seen from the `side` camera (the tip swings towards
  +x), as in one_link_arm.xml. q_2 is the elbow angle relative to link 1.

  Link i: length l_i, mass m_i with its centre of mass l_ci along the link from its joint,
  inertia I_i about the centre of mass and the joint axis (the <inertial> below):
      l_1 = 0.5 m,  m_1 = 1.2 kg, l_c1 = 0.25 m, I_1 = 0.025 kg m^2
      l_2 = 0.4 m,  m_2 = 0.8 kg, l_c2 = 0.2 m,  I_2 = 0.012 kg m^2
  Joint damping B = diag(0.3, 0.2) N m s/rad; no armature, no friction; no contacts (every
  moving geom has contype = conaffinity = 0); joint ranges +-2.6 rad (about 149 deg).

  Actuators `shoulder_motor` and `elbow_motor` (gear 1): ctrl = joint torque (N m),
  ctrlrange +-25 and +-10 N m (the largest holding torques are 9.81 (m_1 l_c1 + m_2 l_1)
  = 6.87 and 9.81 m_2 l_c2 = 1.57 N m).
-->
<mujoco model="two_link_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 -9.81" integrator="RK4"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="90" elevation="-10"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.25 0.3" rgb2="0.28 0.31 0.36"
             width="512" height="512" mark="edge" markrgb="0.45 0.48 0.52"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.15"/>
    <material name="steel" rgba="0.55 0.58 0.62 1"/>
    <material name="link1" rgba="0.95 0.55 0.15 1"/>
    <material name="link2" rgba="0.2 0.55 0.9 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="1 -3 4" dir="-0.2 0.6 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" pos="0 0 -1.2" size="0 0 0.1" material="floor"/>
    <geom name="hub" type="cylinder" pos="0 0.05 0" euler="1.5707963267948966 0 0"
          size="0.05 0.03" material="steel" contype="0" conaffinity="0"/>
    <camera name="side" pos="0 -3.2 -0.2" xyaxes="1 0 0 0 0 1" fovy="45"/>

    <body name="link1" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 -1 0" damping="0.3" range="-2.6 2.6"/>
      <inertial pos="0 0 -0.25" mass="1.2" diaginertia="0.025 0.025 1e-4"/>
      <geom name="rod1" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.025" material="link1"
            contype="0" conaffinity="0"/>
      <body name="link2" pos="0 0 -0.5">
        <joint name="elbow" type="hinge" axis="0 -1 0" damping="0.2" range="-2.6 2.6"/>
        <inertial pos="0 0 -0.2" mass="0.8" diaginertia="0.012 0.012 1e-4"/>
        <geom name="rod2" type="capsule" fromto="0 0 0 0 0 -0.4" size="0.02" material="link2"
              contype="0" conaffinity="0"/>
        <site name="tip" pos="0 0 -0.4" size="0.01"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="1" ctrlrange="-25 25"/>
    <motor name="elbow_motor" joint="elbow" gear="1" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
