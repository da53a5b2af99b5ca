<!--
  The SCARA arm of DESIGN section 2 (paper Table 1), for replay in MuJoCo / MJX.

  Frames: the world frame is the DH base frame, and each body frame is the DH frame after
  its link, so body link_i sits at A1...A_i of dvae_jax.robot.dh_chain. A hinge in MJCF
  rotates about an axis through its own `pos` (given in the child's frame), which is how
  link1/link2 put their joint axes at the previous DH origin while their body origins sit
  a_i further along x. link2 carries alpha2 = pi as quat (0 1 0 0), so its joint axis,
  z1 expressed in link2's flipped frame, is (0 0 -1), and the quill (d3) slides down the
  world z axis: the site pen_tip is at (x, y, -d3), the FK of dvae_jax.robot.

  qpos = (theta1, theta2, d3, theta4) in (rad, rad, m, rad), the joint order of robot.py.

  Joint ranges are the Epson T6-B class limits of DESIGN 2, written for reference only:
  limited="false" keeps them out of the simulation, because a limit constraint makes MJX
  run its constraint solver every step (about 4x slower); dvae_jax/replay.py checks the
  commanded and executed joints against the limits in JAX instead.

  Masses and inertias are plausible for a 0.9 m reach arm of that class (not vendor data):
  link1 5 kg, link2 3 kg (with the Z/U motors near its far end), quill 1 kg, tool 0.5 kg,
  plus reflected rotor inertia as armature. Gravity is along the theta axes, so it only
  loads the quill; gravcomp stands for the ball-screw brake that carries the quill's weight
  on the real arm, so the slide's position servo does not hold a static sag.

  Actuators are position servos (MJX rejects <pid>) with velocity gain kv, force limits,
  and explicit joint damping (viscous friction). Gains put each joint's closed loop near
  80 rad/s, critically damped, for its inertia at a mid-workspace pose. Force limits are
  of the order of a T6-class arm's peak torques and leave margin over what the dataset's
  sharpest corners ask for (~320 N m on theta1): while a servo is clamped, MJX 3.17's
  implicitfast keeps that servo's kv in the implicit velocity derivative where C MuJoCo
  drops it, so saturated steps differ between the two (replay flags force_saturated).
  Contacts and all constraints are off.
-->
<mujoco model="scara">
  <compiler angle="radian" inertiafromgeom="false" autolimits="false"/>

  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
    <rgba haze="0.9 0.92 0.95 1"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.75 0.77 0.8 1"/>
    <joint limited="false"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.93 0.93 0.9" rgb2="0.86 0.86 0.83"/>
    <material name="canvas" texture="grid" texrepeat="4 4"/>
    <texture name="sky" type="skybox" builtin="gradient" width="64" height="64"
             rgb1="0.95 0.96 0.98" rgb2="0.75 0.8 0.86"/>
  </asset>

  <worldbody>
    <light pos="0.4 -0.4 1.5" dir="0 0.3 -1" diffuse="0.8 0.8 0.8"/>
    <camera name="side" pos="0.25 -1.25 0.9" xyaxes="0.987 -0.158 0 0.098 0.612 0.785"/>
    <camera name="canvas" pos="0.95 -0.3 0.45" xyaxes="0.651 0.759 0 -0.582 0.499 0.642"/>
    <camera name="top" pos="0.45 0 1.6" xyaxes="1 0 0 0 1 0"/>
    <!-- pedestal below the base frame, and the 0.4 m x 0.4 m canvas at z = -0.10 m -->
    <geom name="pedestal" type="cylinder" fromto="0 0 -0.45 0 0 0.02" size="0.08"
          rgba="0.3 0.3 0.33 1"/>
    <geom name="canvas" type="box" pos="0.6 0 -0.106" size="0.2 0.2 0.005"
          material="canvas"/>

    <body name="link1" pos="0.45 0 0">
      <joint name="theta1" type="hinge" pos="-0.45 0 0" axis="0 0 1"
             range="-2.303834612632515 2.303834612632515" damping="2.0" armature="0.2"/>
      <inertial pos="-0.225 0 0.03" mass="5.0" diaginertia="0.01 0.09 0.09"/>
      <geom type="capsule" fromto="-0.45 0 0.05 0 0 0.05" size="0.05"/>

      <body name="link2" pos="0.45 0 0" quat="0 1 0 0">
        <joint name="theta2" type="hinge" pos="-0.45 0 0" axis="0 0 -1"
               range="-2.6179938779914944 2.6179938779914944" damping="1.0" armature="0.1"/>
        <inertial pos="-0.18 0 0" mass="3.0" diaginertia="0.006 0.05 0.05"/>
        <geom type="capsule" fromto="-0.45 0 0 0 0 0" size="0.04"/>
        <geom type="cylinder" fromto="0 0 -0.02 0 0 -0.12" size="0.045"
              rgba="0.3 0.3 0.33 1"/>

        <body name="link3" gravcomp="1">
          <joint name="d3" type="slide" axis="0 0 1" range="0.0 0.2" damping="20.0"
                 armature="1.0"/>
          <inertial pos="0 0 -0.15" mass="1.0" diaginertia="0.0075 0.0075 0.0005"/>
          <geom type="cylinder" fromto="0 0 -0.02 0 0 -0.30" size="0.012"
                rgba="0.55 0.55 0.6 1"/>

          <body name="link4" gravcomp="1">
            <joint name="theta4" type="hinge" axis="0 0 1"
                   range="-6.283185307179586 6.283185307179586" damping="0.1"
                   armature="0.01"/>
            <inertial pos="0 0 -0.01" mass="0.5" diaginertia="0.0005 0.0005 0.0003"/>
            <geom type="cylinder" fromto="0 0 -0.06 0 0 -0.02" size="0.025"
                  rgba="0.2 0.4 0.8 1"/>
            <geom type="box" pos="0.03 0 -0.04" size="0.01 0.004 0.012"
                  rgba="0.9 0.6 0.1 1"/>
            <geom type="capsule" fromto="0 0 -0.02 0 0 -0.002" size="0.002"
                  rgba="0.1 0.1 0.1 1"/>
            <site name="pen_tip" pos="0 0 0" size="0.004" rgba="0.9 0.1 0.1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="theta1" joint="theta1" kp="12000.0" kv="320.0"
              forcelimited="true" forcerange="-500.0 500.0"/>
    <position name="theta2" joint="theta2" kp="4000.0" kv="100.0"
              forcelimited="true" forcerange="-250.0 250.0"/>
    <position name="d3" joint="d3" kp="16000.0" kv="400.0"
              forcelimited="true" forcerange="-500.0 500.0"/>
    <position name="theta4" joint="theta4" kp="70.0" kv="2.0"
              forcelimited="true" forcerange="-30.0 30.0"/>
  </actuator>
</mujoco>
