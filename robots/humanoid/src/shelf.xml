<mujoco model="chorus_humanoid_shelf">
  <!-- Manipulation variant: the pelvis is bolted to a stand (no freejoint, so the base is the world and
       pinocchio builds a fixed-base model). The legs are present and PD-held at their default pose
       with the soles 1 cm above the floor, so the upper body sees exactly the robot of free.xml. -->
  <include file="common.xml"/>

  <worldbody>
    <light name="key" directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="floor" type="plane" size="5 5 0.05" material="floor"/>
    <!-- The stand, behind the robot: a post on a base plate and a bracket to the back of the pelvis.
         It is a body at the origin, with the pelvis as its child, rather than geoms in the worldbody
         plus a root pelvis at its height: pinocchio 4.1 drops the placement (and the sites) of a
         joint-less root body, so a root pelvis would sit at z = 0 there and lose pelvis_site. A root
         at the origin has no placement to lose, and the pelvis, one level down, keeps both. -->
    <body name="shelf" childclass="prop">
      <geom name="shelf_base" type="box" pos="-0.26 0 0.01" size="0.15 0.25 0.01"/>
      <geom name="shelf_post" type="box" pos="-0.26 0 0.5" size="0.04 0.12 0.5"/>
      <geom name="shelf_bracket" type="box" pos="-0.15 0 0.9952" size="0.07 0.06 0.04"/>
      <!-- 0.9852 puts the soles on the floor at the default pose; 1 cm more keeps them off it. -->
      <body name="pelvis" pos="0 0 0.9952" childclass="robot">
        <include file="pelvis_tree.xml"/>
      </body>
    </body>
  </worldbody>

  <include file="control.xml"/>

  <keyframe>
    <!-- The spec's default pose. qpos is in tree order (left leg, right leg, waist, head, left arm,
         left hand, right arm, right hand), which differs from the spec's order: map by joint name.
         ctrl is in actuator = spec order. -->
    <key name="home"
         qpos="0 0 -0.25 0.5 -0.25 0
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
