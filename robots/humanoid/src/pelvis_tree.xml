<mujoco>
  <!-- The body of the robot below (and including) the pelvis: its inertia, sites and every child link.
       It is included *inside* the variant's <body name="pelvis">, so a variant decides only how the
       pelvis is held (welded on a shelf, or a freejoint) and the tree stays one text for both.

       Conventions, all links at q = 0: standing straight, arms hanging, palms facing the thighs,
       thumbs forward; every body frame parallel to the world (x forward, y left, z up), so every axis
       below is a world axis at q = 0 and pinocchio gets axis-aligned revolute joints.
       Signs (see spec.yaml): +pitch about +y bends the leg/arm/torso "forward-down": negative hip,
       shoulder and elbow pitch swing the limb forward, positive knee pitch folds the shank back,
       positive waist pitch leans forward, positive head pitch looks down; +yaw about +z turns left;
       rolls are about +x for both sides (so the spec's left/right limits are mirror images).
       Hands are mirror images of each other, so their axes are mirrored (see the hands below) and a
       positive value closes a finger on either hand.
       Masses are on the geoms (so mujoco and pinocchio compute the same inertias) and add up to ~55 kg:
       pelvis 7, legs 2 x 10.4, waist and torso 15, head 2.1, arms 2 x 5.0 (of which the hand 0.5). -->
  <geom name="pelvis" type="box" size="0.08 0.13 0.06" mass="7"/>
  <!-- Base frame (spec base_frame) and the IMU, at the pelvis centre, axes as the pelvis. -->
  <site name="pelvis_site" pos="0 0 0"/>
  <site name="imu_site" pos="0 0 0"/>

  <!-- ============================== left leg ============================== -->
  <!-- Hip joints 0.20 m apart and 0.10 m wide feet: a 0.30 m wide support polygon lets the robot stand
       on PD alone. Thigh 0.40, shank 0.40, ankle 0.06 above the sole; at the default pose (hip -0.25,
       knee 0.5, ankle -0.25) the ankle is right under the hip and the sole is flat. -->
  <body name="left_hip_roll_link" pos="0 0.10 -0.05" childclass="leg">
    <joint name="left_hip_roll" axis="1 0 0" range="-0.09 0.79"/>
    <geom type="cylinder" fromto="-0.05 0 0 0.05 0 0" size="0.045" mass="1.2" material="joint"/>
    <body name="left_hip_yaw_link" pos="0 0 -0.06">
      <joint name="left_hip_yaw" axis="0 0 1" range="-0.7 0.7"/>
      <geom type="cylinder" fromto="0 0 0.03 0 0 -0.03" size="0.05" mass="1.2" material="joint"/>
      <body name="left_thigh" pos="0 0 -0.04">
        <joint name="left_hip_pitch" axis="0 1 0" range="-1.75 0.7"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.40" size="0.06" mass="4.5"/>
        <body name="left_shank" pos="0 0 -0.40">
          <joint name="left_knee_pitch" axis="0 1 0" range="-0.09 1.92"/>
          <geom type="capsule" fromto="0 0 -0.02 0 0 -0.37" size="0.05" mass="2.5"/>
          <body name="left_ankle_pitch_link" pos="0 0 -0.40">
            <joint name="left_ankle_pitch" axis="0 1 0" range="-1.05 0.52"/>
            <geom type="sphere" size="0.03" mass="0.2" material="joint"/>
            <!-- Pitch and roll axes cross at the ankle, like a GR-1 ankle. -->
            <body name="left_foot" pos="0 0 0">
              <joint name="left_ankle_roll" axis="1 0 0" range="-0.44 0.44"/>
              <!-- 0.23 m long, toe 0.145 ahead of the ankle, heel 0.085 behind. -->
              <geom name="left_foot" class="foot" type="box" pos="0.03 0 -0.04" size="0.115 0.05 0.02" mass="0.8"/>
              <site name="left_foot_site" pos="0.03 0 -0.06"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>

  <!-- ============================== right leg (left mirrored in y) ============================== -->
  <body name="right_hip_roll_link" pos="0 -0.10 -0.05" childclass="leg">
    <joint name="right_hip_roll" axis="1 0 0" range="-0.79 0.09"/>
    <geom type="cylinder" fromto="-0.05 0 0 0.05 0 0" size="0.045" mass="1.2" material="joint"/>
    <body name="right_hip_yaw_link" pos="0 0 -0.06">
      <joint name="right_hip_yaw" axis="0 0 1" range="-0.7 0.7"/>
      <geom type="cylinder" fromto="0 0 0.03 0 0 -0.03" size="0.05" mass="1.2" material="joint"/>
      <body name="right_thigh" pos="0 0 -0.04">
        <joint name="right_hip_pitch" axis="0 1 0" range="-1.75 0.7"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.40" size="0.06" mass="4.5"/>
        <body name="right_shank" pos="0 0 -0.40">
          <joint name="right_knee_pitch" axis="0 1 0" range="-0.09 1.92"/>
          <geom type="capsule" fromto="0 0 -0.02 0 0 -0.37" size="0.05" mass="2.5"/>
          <body name="right_ankle_pitch_link" pos="0 0 -0.40">
            <joint name="right_ankle_pitch" axis="0 1 0" range="-1.05 0.52"/>
            <geom type="sphere" size="0.03" mass="0.2" material="joint"/>
            <body name="right_foot" pos="0 0 0">
              <joint name="right_ankle_roll" axis="1 0 0" range="-0.44 0.44"/>
              <geom name="right_foot" class="foot" type="box" pos="0.03 0 -0.04" size="0.115 0.05 0.02" mass="0.8"/>
              <site name="right_foot_site" pos="0.03 0 -0.06"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>

  <!-- ============================== waist, torso ============================== -->
  <body name="waist_yaw_link" pos="0 0 0.08" childclass="waist">
    <joint name="waist_yaw" axis="0 0 1" range="-1.05 1.05"/>
    <geom type="cylinder" fromto="0 0 -0.02 0 0 0.03" size="0.06" mass="1.0" material="joint"/>
    <body name="waist_pitch_link" pos="0 0 0.05">
      <joint name="waist_pitch" axis="0 1 0" range="-0.52 1.22"/>
      <geom type="cylinder" fromto="0 -0.06 0 0 0.06 0" size="0.045" mass="1.0" material="joint"/>
      <body name="torso" pos="0 0 0.03">
        <joint name="waist_roll" axis="1 0 0" range="-0.7 0.7"/>
        <!-- Shoulders 0.24 above the waist roll axis, 0.46 m apart (0.19 + 0.04 each side). -->
        <geom name="torso" type="box" pos="0 0 0.15" size="0.09 0.14 0.14" mass="13"/>

        <!-- ============================== head ============================== -->
        <body name="neck" pos="0 0 0.29" childclass="head">
          <joint name="head_yaw" axis="0 0 1" range="-1.2 1.2"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.03" mass="0.3" material="joint"/>
          <body name="head_pitch_link" pos="0 0 0.05">
            <joint name="head_pitch" axis="0 1 0" range="-0.5 0.9"/>
            <geom type="cylinder" fromto="0 -0.035 0 0 0.035 0" size="0.025" mass="0.3" material="joint"/>
            <body name="head" pos="0 0 0">
              <joint name="head_roll" axis="1 0 0" range="-0.35 0.35"/>
              <geom name="head" type="sphere" pos="0 0 0.08" size="0.095" mass="1.4"/>
              <geom name="visor" type="box" pos="0.08 0 0.085" size="0.025 0.07 0.03" mass="0.1" material="visor"/>
              <!-- Head frame (spec head_frame): at the camera, x forward, z up, like the head. -->
              <site name="head_camera_site" pos="0.106 0 0.085"/>
              <!-- MJCF cameras look along their -z with +y up: x_cam = -y_head, y_cam = +z_head puts
                   the optical axis on +x_head. fovy matches the spec's head cameras. -->
              <camera name="head_camera" pos="0.106 0 0.085" xyaxes="0 -1 0 0 0 1" fovy="70"/>
            </body>
          </body>
        </body>

        <!-- ============================== left arm ============================== -->
        <!-- Upper arm 0.28 (shoulder roll axis to elbow), forearm 0.25 (elbow to wrist). -->
        <body name="left_shoulder_pitch_link" pos="0 0.19 0.24" childclass="arm">
          <joint name="left_shoulder_pitch" axis="0 1 0" range="-2.79 1.92"/>
          <geom type="cylinder" fromto="0 -0.04 0 0 0.02 0" size="0.045" mass="0.8" material="joint"/>
          <body name="left_shoulder_roll_link" pos="0 0.04 0">
            <joint name="left_shoulder_roll" axis="1 0 0" range="-0.57 3.27"/>
            <geom type="cylinder" fromto="-0.04 0 0 0.04 0 0" size="0.04" mass="0.8" material="joint"/>
            <body name="left_upper_arm" pos="0 0 -0.06">
              <joint name="left_shoulder_yaw" axis="0 0 1" range="-2.97 2.97"/>
              <geom type="capsule" fromto="0 0 0 0 0 -0.18" size="0.045" mass="1.5"/>
              <body name="left_forearm" pos="0 0 -0.22">
                <joint name="left_elbow_pitch" axis="0 1 0" range="-2.27 0.1"/>
                <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.04" mass="1.0"/>
                <body name="left_wrist_yaw_link" pos="0 0 -0.15">
                  <joint name="left_wrist_yaw" axis="0 0 1" range="-2.97 2.97"/>
                  <geom type="capsule" fromto="0 0 0 0 0 -0.07" size="0.035" mass="0.25"/>
                  <body name="left_wrist_roll_link" pos="0 0 -0.10">
                    <joint name="left_wrist_roll" axis="1 0 0" range="-0.96 0.87"/>
                    <geom type="cylinder" fromto="-0.02 0 0 0.02 0 0" size="0.025" mass="0.15" material="joint"/>
                    <!-- ============ left hand: palm faces -y, thumb on +x, fingers along -z ============ -->
                    <body name="left_hand" pos="0 0 0" childclass="hand">
                      <joint name="left_wrist_pitch" axis="0 1 0" range="-0.61 0.61"/>
                      <geom name="left_palm" type="box" pos="0 0 -0.06" size="0.04 0.015 0.045" mass="0.35"/>
                      <!-- Grasp frame, 2 cm in front of the palm centre: x along the fingers, z out of
                           the palm (the approach direction), y towards the thumb. -->
                      <site name="left_hand_ee" pos="0 -0.035 -0.075" xyaxes="0 0 -1 1 0 0"/>
                      <!-- On the palm side of the wrist, 3 cm off the palm, looking along the fingers
                           and tilted 0.3 rad away from the palm: the grasp region (between the fingers
                           and the thumb) is mid-image and the fingers show at the image's left edge. On
                           the back of the hand it would see mostly the hand. Image up is the thumb. -->
                      <camera name="left_wrist_camera" pos="0 -0.045 0.005" xyaxes="0 -0.95534 0.29552 1 0 0" fovy="80"/>
                      <!-- Fingers: one actuated hinge each (rotation about -x closes towards -y, the
                           palm), two capsules fixed 0.35 rad apart, like an Ability hand's linked
                           phalanges frozen at a mid bend. Knuckles 19 mm apart, 2 mm clearance. -->
                      <body name="left_index_link" pos="0.0285 -0.003 -0.105">
                        <joint name="left_index" axis="-1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.045" size="0.0085" mass="0.015"/>
                        <geom name="left_index_tip" type="capsule" fromto="0 0 -0.045 0 -0.0120 -0.0779" size="0.008" mass="0.01"/>
                      </body>
                      <body name="left_middle_link" pos="0.0095 -0.003 -0.105">
                        <joint name="left_middle" axis="-1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.05" size="0.0085" mass="0.015"/>
                        <geom name="left_middle_tip" type="capsule" fromto="0 0 -0.05 0 -0.0130 -0.0857" size="0.008" mass="0.01"/>
                      </body>
                      <body name="left_ring_link" pos="-0.0095 -0.003 -0.105">
                        <joint name="left_ring" axis="-1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.045" size="0.0085" mass="0.015"/>
                        <geom name="left_ring_tip" type="capsule" fromto="0 0 -0.045 0 -0.0120 -0.0779" size="0.008" mass="0.01"/>
                      </body>
                      <body name="left_pinky_link" pos="-0.0285 -0.003 -0.105">
                        <joint name="left_pinky" axis="-1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.038" size="0.0085" mass="0.015"/>
                        <geom name="left_pinky_tip" type="capsule" fromto="0 0 -0.038 0 -0.0103 -0.0662" size="0.008" mass="0.01"/>
                      </body>
                      <!-- Thumb: thumb_yaw swings it about the palm's long axis from beside the palm
                           (0) round in front of it (-2.09, opposition); thumb_pitch then flexes it
                           towards the fingertips. -->
                      <body name="left_thumb_yaw_link" pos="0.032 -0.01 -0.045">
                        <joint name="left_thumb_yaw" axis="0 0 1" range="-2.09 0"/>
                        <geom type="capsule" fromto="0 0 0 0.018 0 0" size="0.011" mass="0.012"/>
                        <body name="left_thumb_link" pos="0.02 0 0">
                          <joint name="left_thumb_pitch" axis="0 1 0" range="0 1.0"/>
                          <geom type="capsule" fromto="0 0 0 0.0395 0 -0.0216" size="0.0095" mass="0.025"/>
                          <geom name="left_thumb_tip" type="capsule" fromto="0.0395 0 -0.0216 0.0674 0 -0.0503" size="0.009" mass="0.013"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>

        <!-- ============================== right arm (left mirrored in y) ============================== -->
        <body name="right_shoulder_pitch_link" pos="0 -0.19 0.24" childclass="arm">
          <joint name="right_shoulder_pitch" axis="0 1 0" range="-2.79 1.92"/>
          <geom type="cylinder" fromto="0 0.04 0 0 -0.02 0" size="0.045" mass="0.8" material="joint"/>
          <body name="right_shoulder_roll_link" pos="0 -0.04 0">
            <joint name="right_shoulder_roll" axis="1 0 0" range="-3.27 0.57"/>
            <geom type="cylinder" fromto="-0.04 0 0 0.04 0 0" size="0.04" mass="0.8" material="joint"/>
            <body name="right_upper_arm" pos="0 0 -0.06">
              <joint name="right_shoulder_yaw" axis="0 0 1" range="-2.97 2.97"/>
              <geom type="capsule" fromto="0 0 0 0 0 -0.18" size="0.045" mass="1.5"/>
              <body name="right_forearm" pos="0 0 -0.22">
                <joint name="right_elbow_pitch" axis="0 1 0" range="-2.27 0.1"/>
                <geom type="capsule" fromto="0 0 0 0 0 -0.14" size="0.04" mass="1.0"/>
                <body name="right_wrist_yaw_link" pos="0 0 -0.15">
                  <joint name="right_wrist_yaw" axis="0 0 1" range="-2.97 2.97"/>
                  <geom type="capsule" fromto="0 0 0 0 0 -0.07" size="0.035" mass="0.25"/>
                  <body name="right_wrist_roll_link" pos="0 0 -0.10">
                    <joint name="right_wrist_roll" axis="1 0 0" range="-0.87 0.96"/>
                    <geom type="cylinder" fromto="-0.02 0 0 0.02 0 0" size="0.025" mass="0.15" material="joint"/>
                    <!-- ============ right hand: palm faces +y, thumb on +x, fingers along -z ============
                         Mirror of the left hand: y negated, and rotations about x and z reverse under
                         the mirror, so the finger axes are +x and the thumb yaw axis is -z. -->
                    <body name="right_hand" pos="0 0 0" childclass="hand">
                      <joint name="right_wrist_pitch" axis="0 1 0" range="-0.61 0.61"/>
                      <geom name="right_palm" type="box" pos="0 0 -0.06" size="0.04 0.015 0.045" mass="0.35"/>
                      <!-- x along the fingers, z out of the palm, so y points to the little finger. -->
                      <site name="right_hand_ee" pos="0 0.035 -0.075" xyaxes="0 0 -1 -1 0 0"/>
                      <camera name="right_wrist_camera" pos="0 0.045 0.005" xyaxes="0 -0.95534 -0.29552 1 0 0" fovy="80"/>
                      <body name="right_index_link" pos="0.0285 0.003 -0.105">
                        <joint name="right_index" axis="1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.045" size="0.0085" mass="0.015"/>
                        <geom name="right_index_tip" type="capsule" fromto="0 0 -0.045 0 0.0120 -0.0779" size="0.008" mass="0.01"/>
                      </body>
                      <body name="right_middle_link" pos="0.0095 0.003 -0.105">
                        <joint name="right_middle" axis="1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.05" size="0.0085" mass="0.015"/>
                        <geom name="right_middle_tip" type="capsule" fromto="0 0 -0.05 0 0.0130 -0.0857" size="0.008" mass="0.01"/>
                      </body>
                      <body name="right_ring_link" pos="-0.0095 0.003 -0.105">
                        <joint name="right_ring" axis="1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.045" size="0.0085" mass="0.015"/>
                        <geom name="right_ring_tip" type="capsule" fromto="0 0 -0.045 0 0.0120 -0.0779" size="0.008" mass="0.01"/>
                      </body>
                      <body name="right_pinky_link" pos="-0.0285 0.003 -0.105">
                        <joint name="right_pinky" axis="1 0 0" range="0 1.65"/>
                        <geom type="capsule" fromto="0 0 0 0 0 -0.038" size="0.0085" mass="0.015"/>
                        <geom name="right_pinky_tip" type="capsule" fromto="0 0 -0.038 0 0.0103 -0.0662" size="0.008" mass="0.01"/>
                      </body>
                      <body name="right_thumb_yaw_link" pos="0.032 0.01 -0.045">
                        <joint name="right_thumb_yaw" axis="0 0 -1" range="-2.09 0"/>
                        <geom type="capsule" fromto="0 0 0 0.018 0 0" size="0.011" mass="0.012"/>
                        <body name="right_thumb_link" pos="0.02 0 0">
                          <joint name="right_thumb_pitch" axis="0 1 0" range="0 1.0"/>
                          <geom type="capsule" fromto="0 0 0 0.0395 0 -0.0216" size="0.0095" mass="0.025"/>
                          <geom name="right_thumb_tip" type="capsule" fromto="0.0395 0 -0.0216 0.0674 0 -0.0503" size="0.009" mass="0.013"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujoco>
