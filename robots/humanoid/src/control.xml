<mujoco>
  <!-- Contacts the collision bits in common.xml leave on but that only fight the actuators: the thumb's
       flexing link rests against the palm it is mounted on (its grandparent, which mujoco's
       parent-child filter does not cover). -->
  <contact>
    <exclude body1="left_hand" body2="left_thumb_link"/>
    <exclude body1="right_hand" body2="right_thumb_link"/>
  </contact>

  <!-- One position actuator per joint, named like its joint, in spec.yaml order: actuator i is joint i
       of every joint vector on the bus, so ctrl can be written straight from a target vector.
       kp, kv (= the spec's kd), ctrlrange (= the joint limits) and forcerange (= the effort limit)
       are the spec's numbers; tests/test_robot_models.py checks them. -->
  <actuator>
    <!-- left_leg -->
    <position name="left_hip_roll" joint="left_hip_roll" kp="300" kv="20" ctrlrange="-0.09 0.79" forcerange="-150 150"/>
    <position name="left_hip_yaw" joint="left_hip_yaw" kp="200" kv="20" ctrlrange="-0.7 0.7" forcerange="-150 150"/>
    <position name="left_hip_pitch" joint="left_hip_pitch" kp="400" kv="20" ctrlrange="-1.75 0.7" forcerange="-150 150"/>
    <position name="left_knee_pitch" joint="left_knee_pitch" kp="600" kv="20" ctrlrange="-0.09 1.92" forcerange="-150 150"/>
    <position name="left_ankle_pitch" joint="left_ankle_pitch" kp="800" kv="20" ctrlrange="-1.05 0.52" forcerange="-150 150"/>
    <position name="left_ankle_roll" joint="left_ankle_roll" kp="300" kv="20" ctrlrange="-0.44 0.44" forcerange="-150 150"/>
    <!-- right_leg -->
    <position name="right_hip_roll" joint="right_hip_roll" kp="300" kv="20" ctrlrange="-0.79 0.09" forcerange="-150 150"/>
    <position name="right_hip_yaw" joint="right_hip_yaw" kp="200" kv="20" ctrlrange="-0.7 0.7" forcerange="-150 150"/>
    <position name="right_hip_pitch" joint="right_hip_pitch" kp="400" kv="20" ctrlrange="-1.75 0.7" forcerange="-150 150"/>
    <position name="right_knee_pitch" joint="right_knee_pitch" kp="600" kv="20" ctrlrange="-0.09 1.92" forcerange="-150 150"/>
    <position name="right_ankle_pitch" joint="right_ankle_pitch" kp="800" kv="20" ctrlrange="-1.05 0.52" forcerange="-150 150"/>
    <position name="right_ankle_roll" joint="right_ankle_roll" kp="300" kv="20" ctrlrange="-0.44 0.44" forcerange="-150 150"/>
    <!-- waist -->
    <position name="waist_yaw" joint="waist_yaw" kp="500" kv="10" ctrlrange="-1.05 1.05" forcerange="-100 100"/>
    <position name="waist_pitch" joint="waist_pitch" kp="500" kv="10" ctrlrange="-0.52 1.22" forcerange="-100 100"/>
    <position name="waist_roll" joint="waist_roll" kp="500" kv="10" ctrlrange="-0.7 0.7" forcerange="-100 100"/>
    <!-- head -->
    <position name="head_yaw" joint="head_yaw" kp="20" kv="1" ctrlrange="-1.2 1.2" forcerange="-10 10"/>
    <position name="head_pitch" joint="head_pitch" kp="20" kv="1" ctrlrange="-0.5 0.9" forcerange="-10 10"/>
    <position name="head_roll" joint="head_roll" kp="20" kv="1" ctrlrange="-0.35 0.35" forcerange="-10 10"/>
    <!-- left_arm -->
    <position name="left_shoulder_pitch" joint="left_shoulder_pitch" kp="120" kv="4" ctrlrange="-2.79 1.92" forcerange="-60 60"/>
    <position name="left_shoulder_roll" joint="left_shoulder_roll" kp="120" kv="4" ctrlrange="-0.57 3.27" forcerange="-60 60"/>
    <position name="left_shoulder_yaw" joint="left_shoulder_yaw" kp="120" kv="4" ctrlrange="-2.97 2.97" forcerange="-60 60"/>
    <position name="left_elbow_pitch" joint="left_elbow_pitch" kp="120" kv="4" ctrlrange="-2.27 0.1" forcerange="-60 60"/>
    <position name="left_wrist_yaw" joint="left_wrist_yaw" kp="120" kv="4" ctrlrange="-2.97 2.97" forcerange="-60 60"/>
    <position name="left_wrist_roll" joint="left_wrist_roll" kp="120" kv="4" ctrlrange="-0.96 0.87" forcerange="-60 60"/>
    <position name="left_wrist_pitch" joint="left_wrist_pitch" kp="120" kv="4" ctrlrange="-0.61 0.61" forcerange="-60 60"/>
    <!-- right_arm -->
    <position name="right_shoulder_pitch" joint="right_shoulder_pitch" kp="120" kv="4" ctrlrange="-2.79 1.92" forcerange="-60 60"/>
    <position name="right_shoulder_roll" joint="right_shoulder_roll" kp="120" kv="4" ctrlrange="-3.27 0.57" forcerange="-60 60"/>
    <position name="right_shoulder_yaw" joint="right_shoulder_yaw" kp="120" kv="4" ctrlrange="-2.97 2.97" forcerange="-60 60"/>
    <position name="right_elbow_pitch" joint="right_elbow_pitch" kp="120" kv="4" ctrlrange="-2.27 0.1" forcerange="-60 60"/>
    <position name="right_wrist_yaw" joint="right_wrist_yaw" kp="120" kv="4" ctrlrange="-2.97 2.97" forcerange="-60 60"/>
    <position name="right_wrist_roll" joint="right_wrist_roll" kp="120" kv="4" ctrlrange="-0.87 0.96" forcerange="-60 60"/>
    <position name="right_wrist_pitch" joint="right_wrist_pitch" kp="120" kv="4" ctrlrange="-0.61 0.61" forcerange="-60 60"/>
    <!-- left_hand -->
    <position name="left_index" joint="left_index" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="left_middle" joint="left_middle" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="left_ring" joint="left_ring" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="left_pinky" joint="left_pinky" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="left_thumb_yaw" joint="left_thumb_yaw" kp="3" kv="0.1" ctrlrange="-2.09 0" forcerange="-2 2"/>
    <position name="left_thumb_pitch" joint="left_thumb_pitch" kp="3" kv="0.1" ctrlrange="0 1" forcerange="-2 2"/>
    <!-- right_hand -->
    <position name="right_index" joint="right_index" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="right_middle" joint="right_middle" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="right_ring" joint="right_ring" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="right_pinky" joint="right_pinky" kp="3" kv="0.1" ctrlrange="0 1.65" forcerange="-2 2"/>
    <position name="right_thumb_yaw" joint="right_thumb_yaw" kp="3" kv="0.1" ctrlrange="-2.09 0" forcerange="-2 2"/>
    <position name="right_thumb_pitch" joint="right_thumb_pitch" kp="3" kv="0.1" ctrlrange="0 1" forcerange="-2 2"/>
  </actuator>

  <!-- The pelvis IMU, as a real robot's state estimator would read it (body frame of imu_site). -->
  <sensor>
    <gyro name="imu_gyro" site="imu_site"/>
    <accelerometer name="imu_accel" site="imu_site"/>
    <framequat name="imu_quat" objtype="site" objname="imu_site"/>
  </sensor>
</mujoco>
