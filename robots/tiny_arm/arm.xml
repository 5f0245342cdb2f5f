<mujoco model="chorus_tiny_arm">
  <!-- A second robot, to show that a robot is an MJCF plus a spec.yaml and no code: a 3-joint
       table-top arm (base yaw, shoulder pitch, elbow pitch) with a two-finger gripper, 5 joints.
       One self-contained file, because pinocchio 4.1 does not follow <include>.
       At q = 0 the arm points straight up; +pitch about +y tips it forward (+x); a positive finger
       value closes that finger. Masses are on the geoms so mujoco and pinocchio agree on inertia. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <statistic center="0.2 0 0.3" extent="1.0"/>
  <visual>
    <!-- Cheap CPU rendering: no shadow map, no multisampling. -->
    <quality shadowsize="0" offsamples="0"/>
  </visual>

  <default>
    <default class="arm">
      <joint type="hinge" limited="true" armature="0.01"/>
      <!-- Links touch the world and objects (contype 1) but not each other. -->
      <geom contype="2" conaffinity="1" condim="3" rgba="0.85 0.55 0.2 1"/>
      <site group="4" size="0.01"/>
      <default class="finger">
        <joint armature="0.001"/>
        <geom condim="4" friction="1 0.02 0.002" rgba="0.2 0.2 0.22 1"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="128" height="128" rgb1="0.3 0.3 0.33" rgb2="0.45 0.45 0.48"/>
    <material name="floor" texture="grid" texrepeat="6 6"/>
  </asset>

  <worldbody>
    <light directional="true" pos="0 0 2" dir="0.2 0.1 -1" castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>
    <!-- The pedestal is the root, at the origin, and the base frame one body down: pinocchio 4.1
         drops the placement and the sites of a joint-less root body, so neither may live on it. -->
    <body name="pedestal">
      <geom name="pedestal" type="cylinder" size="0.08 0.02" pos="0 0 0.02" contype="2" conaffinity="1" mass="0" rgba="0.3 0.3 0.3 1"/>
      <body name="base" pos="0 0 0.04" childclass="arm">
        <site name="base_site"/>
        <body name="turntable" pos="0 0 0">
          <joint name="base_yaw" axis="0 0 1" range="-2.9 2.9"/>
          <geom type="cylinder" fromto="0 0 0 0 0 0.06" size="0.05" mass="0.5"/>
          <body name="upper_link" pos="0 0 0.08">
            <joint name="shoulder_pitch" axis="0 1 0" range="-1.6 1.6"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.25" size="0.03" mass="0.8"/>
            <body name="fore_link" pos="0 0 0.25">
              <joint name="elbow_pitch" axis="0 1 0" range="-0.1 2.6"/>
              <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.025" mass="0.5"/>
              <body name="gripper" pos="0 0 0.22">
                <geom name="gripper_palm" type="box" pos="0 0 0.01" size="0.02 0.04 0.01" mass="0.2"/>
                <!-- Grasp frame between the fingertips, z along the approach direction. -->
                <site name="gripper_ee" pos="0 0 0.07"/>
                <!-- Beside the palm, looking out along the fingers (+z; an MJCF camera looks along
                     its -z, and x_cam = +y, y_cam = +x makes z_cam = -z), image up = +x. -->
                <camera name="wrist_camera" pos="-0.04 0 0" xyaxes="0 1 0 1 0 0" fovy="60"/>
                <body name="left_finger_link" pos="0 0.03 0.02" childclass="finger">
                  <joint name="left_finger" axis="1 0 0" range="0 0.6"/>
                  <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.008" mass="0.03"/>
                </body>
                <body name="right_finger_link" pos="0 -0.03 0.02" childclass="finger">
                  <joint name="right_finger" axis="-1 0 0" range="0 0.6"/>
                  <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.008" mass="0.03"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Spec order, named like the joints; kp / kv / ranges / effort are the spec's numbers. -->
  <actuator>
    <position name="base_yaw" joint="base_yaw" kp="50" kv="2" ctrlrange="-2.9 2.9" forcerange="-20 20"/>
    <position name="shoulder_pitch" joint="shoulder_pitch" kp="150" kv="4" ctrlrange="-1.6 1.6" forcerange="-20 20"/>
    <position name="elbow_pitch" joint="elbow_pitch" kp="100" kv="3" ctrlrange="-0.1 2.6" forcerange="-10 10"/>
    <position name="left_finger" joint="left_finger" kp="2" kv="0.05" ctrlrange="0 0.6" forcerange="-1 1"/>
    <position name="right_finger" joint="right_finger" kp="2" kv="0.05" ctrlrange="0 0.6" forcerange="-1 1"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0.5 1.2 0 0" ctrl="0 0.5 1.2 0 0"/>
  </keyframe>
</mujoco>
