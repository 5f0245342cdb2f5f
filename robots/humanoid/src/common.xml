<mujoco>
  <!-- Everything both variants share except the kinematic tree: compiler, physics, rendering, classes. -->
  <!-- Angles in radians everywhere so that spec.yaml limits can be copied verbatim into `range`. -->
  <compiler angle="radian" autolimits="true"/>
  <!-- 500 Hz physics (the sim service steps 5x per 10 ms control tick). implicitfast integrates the
       actuator kv implicitly, which keeps the light fingers (kd 0.1 against a link inertia of ~5e-5 kg m^2
       plus armature) stable at this step. Elliptic cones with impratio 10 make fingertip friction stiff enough to
       hold a plate or an eraser without creeping. -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <!-- Sets the viewer's framing and, through extent, the cameras' near plane (0.01 * extent). -->
  <statistic center="0 0 0.9" extent="1.8"/>
  <visual>
    <!-- CPU (llvmpipe) rendering: shadows and multisampling cost ~50 ms a frame, without them ~1-2 ms. -->
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <default class="robot">
      <!-- limited="true" is spelled out (autolimits would infer it) because pinocchio reads this flag.
           Armature stands in for reflected rotor inertia: it is what real geared joints have, and it
           keeps the PD loops well conditioned. kd lives in the actuators (kv), not here, so that the
           whole PD torque is clipped by the effort limit like on a real drive. -->
      <joint type="hinge" limited="true" armature="0.02" damping="0"/>
      <!-- Robot links: contype 2 / conaffinity 1 collide with the world and objects (contype 1) but
           never with each other, so adjacent links may overlap at the joints and the body costs no
           self-collision checks. Hands and feet get their own bits below. -->
      <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001" material="shell"/>
      <site group="4" size="0.01" rgba="1 0.2 0.2 1"/>
      <default class="leg">
        <joint armature="0.05"/>
      </default>
      <default class="foot">
        <!-- Feet also collide with each other (bit 8), so a walking policy cannot cross its legs. -->
        <geom contype="8" conaffinity="9" friction="1 0.01 0.001" material="sole"/>
      </default>
      <default class="waist">
        <joint armature="0.05"/>
      </default>
      <default class="head">
        <joint armature="0.005"/>
      </default>
      <default class="arm">
        <joint armature="0.02"/>
      </default>
      <default class="hand">
        <joint armature="0.0005"/>
        <!-- Hand geoms (bit 4) touch the world, objects, the other hand and the other fingers of the
             same hand (thumb against index is how a pinch closes); condim 4 adds torsional friction
             so a pinched plate does not spin about the contact normal. -->
        <geom contype="4" conaffinity="5" condim="4" friction="1 0.02 0.002" material="hand"/>
      </default>
    </default>
    <!-- Static props (the shelf): drawn, never touched, massless in every parser. -->
    <default class="prop">
      <geom contype="0" conaffinity="0" mass="0" material="prop"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.25 0.27 0.30" rgb2="0.38 0.40 0.43"/>
    <material name="floor" texture="grid" texrepeat="10 10"/>
    <material name="shell" rgba="0.82 0.83 0.85 1"/>
    <material name="joint" rgba="0.25 0.26 0.28 1"/>
    <material name="sole" rgba="0.12 0.12 0.12 1"/>
    <material name="hand" rgba="0.30 0.31 0.34 1"/>
    <material name="visor" rgba="0.05 0.05 0.08 1"/>
    <material name="prop" rgba="0.45 0.35 0.25 1"/>
  </asset>
</mujoco>
