<mujoco model="chorus_humanoid_free">
  <!-- Loco-manipulation variant: the pelvis hangs on a freejoint and the robot stands on the floor.
       pinocchio turns the freejoint into its free-flyer root (nq = 7 + 44, quaternion x y z w). -->
  <include file="common.xml"/>

  <worldbody>
    <light name="key" directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="floor" type="plane" size="5 5 0.05" material="floor"/>

    <!-- 1.01 m puts the soles on the floor with straight legs (qpos0, after mj_resetData); the home
         keyframe lowers the pelvis to 0.9852 for the bent-knee default pose. -->
    <body name="pelvis" pos="0 0 1.01" childclass="robot">
      <freejoint name="floating_base"/>
      <include file="pelvis_tree.xml"/>
    </body>
  </worldbody>

  <include file="control.xml"/>

  <keyframe>
    <!-- The spec's default pose, standing. qpos: pelvis position and quaternion (w x y z), then the
         joints in tree order (left leg, right leg, waist, head, left arm, left hand, right arm,
         right hand; map by joint name). ctrl is in actuator = spec order. -->
    <key name="home"
         qpos="0 0 0.9852 1 0 0 0
               0 0 -0.25 0.5 -0.25 0
               0 0 -0.25 0.5 -0.25 0
               0 0 0
               0 0.7 0
               -0.3 0.2 0 -0.9 0 0 0
               0 0 0 0 0 0
               -0.3 -0.2 0 -0.9 0 0 0
               0 0 0 0 0 0"
         ctrl="0 0 -0.25 0.5 -0.25 0
               0 0 -0.25 0.5 -0.25 0
               0 0 0
               0 0.7 0
               -0.3 0.2 0 -0.9 0 0 0
               -0.3 -0.2 0 -0.9 0 0 0
               0 0 0 0 0 0
               0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
