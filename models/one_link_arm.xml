<!--
  Example 3 of Ho, Wong & Rad (2008): the one-link robot arm

      D q'' + B q' + N sin q = tau,     D = 1 kg m^2,  B = 1 N m s/rad,  N = 10 N m.

  Joint `shoulder` (hinge about -y): q = qpos = 0 hanging straight down, positive
  counter-clockwise as seen from the `side` camera (tip swings towards +x). q is the
  paper's x_1 and q' its x_2, with no sign change. Actuator `joint_torque` (gear 1) applies
  ctrl = tau (N m) about the same axis, so ctrl is the paper's x_3 (motor torque); the
  motor's electrical dynamics M tau' + H tau = u - K_m q' live in fuzzyctl.plants.motor (Python
  layer, or a built-in dcmotor actuator made by fuzzyctl.plants.motor.add_dcmotor).

  Mass properties: a 1 m link made of a uniform rod (mass m_r, pivoted at its end) and a
  tip ball (point mass m_b), with g = 9.81:
      m_r / 2 + m_b = N / (g L) and m_r / 3 + m_b = D / L^2  (L = 1 m)
      => m_r = 6 (N / g - D) = 0.116208 kg, m_b = D - m_r / 3 = 0.961264 kg.
  The body's <inertial> is their sum, written out to full double precision:
      mass m = m_r + m_b = 1.077471967380224 kg
      centre of mass l_c = N / (g m) = 0.9460737937559132 m below the joint
      inertia about the centre of mass, about the joint axis,
          I_c = D - m l_c^2 = 0.035602656721801185 kg m^2
  so that m g l_c = N and I_c + m l_c^2 = D to round-off. The inertia about the link's own
  axis (2e-5, a 2 cm rod) never acts on the hinge. Joint damping = B; no friction, no
  armature, no limits, no contacts (every moving geom has contype = conaffinity = 0).
-->
<mujoco model="one_link_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="90" elevation="-10"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25"
             width="512" height="512"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.25 0.3" rgb2="0.28 0.31 0.36"
             width="512" height="512" mark="edge" markrgb="0.45 0.48 0.52"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.15"/>
    <material name="steel" rgba="0.55 0.58 0.62 1" specular="0.6" shininess="0.6"/>
    <material name="link" rgba="0.95 0.55 0.15 1" specular="0.4" shininess="0.5"/>
    <material name="tip" rgba="0.85 0.2 0.2 1" specular="0.5" shininess="0.6"/>
  </asset>

  <worldbody>
    <light name="key" pos="1 -3 4" dir="-0.2 0.6 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <geom name="floor" type="plane" pos="0 0 -1.6" size="0 0 0.1" material="floor"/>
    <geom name="stand" type="box" pos="0 0.12 -0.75" size="0.05 0.05 0.85" material="steel"
          contype="0" conaffinity="0"/>
    <geom name="hub" type="cylinder" pos="0 0.05 0" euler="1.5707963267948966 0 0"
          size="0.07 0.04" material="steel" contype="0" conaffinity="0"/>
    <camera name="side" pos="0 -4.2 -0.1" xyaxes="1 0 0 0 0 1" fovy="45"/>

    <body name="link" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 -1 0" damping="1" limited="false"/>
      <inertial pos="0 0 -0.9460737937559132" mass="1.077471967380224"
                diaginertia="0.035602656721801185 0.035602656721801185 2e-5"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 -1" size="0.02" material="link"
            contype="0" conaffinity="0"/>
      <geom name="ball" type="sphere" pos="0 0 -1" size="0.07" material="tip"
            contype="0" conaffinity="0"/>
      <site name="tip" pos="0 0 -1" size="0.01"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="joint_torque" joint="shoulder" gear="1"/>
  </actuator>
</mujoco>
